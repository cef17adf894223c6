"""Build steps pyproject.toml cannot declare.

- The fused engine's native module (``tsc/csrc/fused.cpp``), built at install time.
  It is optional: without a C++ compiler the install still succeeds, and tsc falls
  back to the Python engines with one warning (``tsc/fused.py``).
- The Hydra configs: the repository keeps them in the top-level ``conf/``; wheels and
  sdists carry them inside the package as ``tsc/conf`` (``tsc.config.config_dir()``
  finds either).
- The limits the native module shares with Python are defined once, in
  ``tsc/core.py``: they are read from it here and compiled in as macros, with a hash
  of ``fused.cpp`` (so that a test tells a module built from another source). Which
  gates, oracles and streams the module implements it declares itself.
"""

import ast
import hashlib
import sys
from pathlib import Path

from setuptools import Extension, find_namespace_packages, find_packages, setup

flags = [] if sys.platform == "win32" else ["-O3", "-std=c++17", "-ffp-contract=off", "-fvisibility=hidden", "-Wno-psabi"]
# conf/ and each of its folders, as the packages tsc.conf, tsc.conf.scenario, ...


def native_constants() -> list[tuple[str, str]]:
    """``tsc/core.py``'s limits as ``TSC_<NAME>`` macros for ``fused.cpp`` (read, not
    imported: the build has no torch), and ``TSC_SOURCE_HASH`` (``tsc.native.source_hash``)."""
    values = {}
    for node in ast.parse(Path("tsc/core.py").read_text()).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            try:
                values[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    macros = {"ABI_VERSION": values["NATIVE_ABI"],
              **{k: values[k] for k in ("MAX_MEMBERS", "MAX_HORIZON", "MAX_ACTIONS", "MAX_HIDDEN")},
              "SOURCE_HASH": '"' + hashlib.sha256(Path("tsc/csrc/fused.cpp").read_bytes()).hexdigest()[:16] + '"'}
    return [(f"TSC_{k}", str(v)) for k, v in macros.items()]


configs = ["tsc.conf"] + sorted("tsc.conf." + ".".join(p.relative_to("conf").parts)
                                for p in Path("conf").rglob("*") if p.is_dir())

setup(
    # hydra_plugins itself too: an editable install then lists the launcher in that namespace, so that Hydra
    # finds it from any folder and for any app
    packages=find_packages(include=["tsc", "tsc.*"]) + find_namespace_packages(include=["hydra_plugins*"])
    + ["tsc.data"] + configs,
    package_dir={"tsc.conf": "conf"},
    include_package_data=False,  # exactly the package_data below (not the C++ source)
    package_data={"tsc": ["py.typed"], "tsc.data": ["*.json"], **{package: ["*.yaml"] for package in configs}},
    ext_modules=[Extension("tsc._fused", sources=["tsc/csrc/fused.cpp"], language="c++", extra_compile_args=flags,
                           define_macros=native_constants(),
                           optional=True)],
)
