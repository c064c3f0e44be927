"""flycam analysis and batch tools."""

__version__ = "0.2.0"
