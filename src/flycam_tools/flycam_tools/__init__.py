"""flycam analysis and batch tools."""

__version__ = "0.1.0"
