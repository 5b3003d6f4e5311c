"""llmnav-local: an offline LLM navigation agent for a simulated Husky robot."""
__version__ = "0.1.0"
