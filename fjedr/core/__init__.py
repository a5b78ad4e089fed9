"""The pure core: parameters (TOML, validation, limits), plant and controller step functions, presets, acceptance.

Imports only :mod:`fjedr.errors` and :mod:`fjedr._version` of fjedr; every other layer builds on it.
"""
