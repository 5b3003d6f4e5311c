"""The agent: tool registry, the navigation tools, grammar, hardened XML parsing, prompt, the loop and transcripts.

Imports without pybullet and without llama_cpp: the world and the model come in as objects.
"""
