"""The version of cosim-bus (one place: the package root, the CLI and the services read it here)."""

__version__ = "0.1.0"
