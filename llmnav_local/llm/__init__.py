"""The language-model layer: the Model protocol, GGUF checks, models.toml, the llama.cpp adapter (`llm.llama`, the only place llama_cpp is imported) and weightless fakes."""
