"""The fused engine's native module (tsc/csrc/fused.cpp), built at install time.

Everything else is declared in pyproject.toml. The extension is optional: without
a C++ compiler the install still succeeds, and tsc falls back to the Python
engines with one warning (tsc/fused.py).
"""

import sys

from setuptools import Extension, setup

flags = [] if sys.platform == "win32" else ["-O3", "-std=c++17", "-ffp-contract=off", "-fvisibility=hidden"]

setup(ext_modules=[Extension("tsc._fused", sources=["tsc/csrc/fused.cpp"], language="c++",
                             extra_compile_args=flags, optional=True)])
