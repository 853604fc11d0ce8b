"""The package version, in one place (importable without importing legjax's layers)."""

__version__ = "0.1.0"
