"""The design files shipped with segctrl, installed as the package data ``segctrl.designs``.

This folder is mapped into the package by pyproject.toml (``package-dir``); read it with
:func:`segctrl.design.shipped_designs` or ``segctrl designs``, and load one by name with
:func:`segctrl.design.load_design` (``load_design("lqr")``).
"""
