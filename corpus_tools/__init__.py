"""corpus-tools: Find-task dialogue annotations to a trained multimodal interaction manager."""

__version__ = "0.1.0"
