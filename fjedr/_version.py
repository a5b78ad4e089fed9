"""The package version (one place: ``fjedr.__version__``, the FMUs' modelDescription, ``fjedr --version``)."""
__version__ = "0.1.0"
