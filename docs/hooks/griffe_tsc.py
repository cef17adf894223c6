"""A Griffe extension (``extensions:`` in ``mkdocs.yml``) for the API pages.

tsc's docstrings are prose that name parameters in backticks and cite code with
reST roles (``:class:`~tsc.rng.CounterRNG```). Before mkdocstrings renders them:

- each role becomes a cross-reference to its object's entry (``[CounterRNG][tsc.rng.CounterRNG]``)
  where that object has one on an API page, else code;
- every function, method and class gets a parameter table (an ``Args:`` section):
  each parameter of its signature, with its type and default, described by the
  docstring's clause that names it (a dataclass's fields by the configuration
  reference's descriptions, :mod:`docs.hooks.options`);
- class attributes with no docstring of their own (``self.x = ...`` in ``__init__``,
  a dataclass's fields: the parameter table has them) are left out, so the pages
  show no source lines.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
from pathlib import Path

import griffe

ROOT = Path(__file__).resolve().parents[2]
_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|obj|exc):`(~?)([\w.]+)`")


def _options_hook():
    spec = importlib.util.spec_from_file_location("docs_options_hook", Path(__file__).with_name("options.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


OPTIONS = _options_hook()


def documented_modules() -> set[str]:
    """The modules the API pages render (``::: tsc.x`` in ``docs/api/*.md``)."""
    return {m for page in (ROOT / "docs" / "api").glob("*.md")
            for m in re.findall(r"^::: ([\w.]+)", page.read_text(encoding="utf-8"), flags=re.M)}


def _objects(obj: griffe.Object):
    yield obj
    for member in list(obj.members.values()):
        public = not member.name.startswith("_") or member.name == "__init__"  # merged into its class's entry
        if not member.is_alias and public and member.parent is obj:
            yield from _objects(member)


class TscDocstrings(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        if pkg.name != "tsc":
            return
        griffe.DataclassesExtension().on_package(pkg=pkg)  # a dataclass's __init__ from its fields, before they go
        pages = documented_modules()
        for obj in list(_objects(pkg)):
            if obj.is_function or obj.is_class:
                _add_parameters(obj)
        for obj in list(_objects(pkg)):
            if obj.is_class:
                _drop_undocumented_attributes(obj)
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = _ROLE.sub(lambda m: _reference(obj, m, pkg, pages), obj.docstring.value)


def _drop_undocumented_attributes(cls: griffe.Class) -> None:
    for name, member in list(cls.members.items()):
        if not member.is_alias and member.is_attribute and member.docstring is None:
            del cls.members[name]


def _reference(obj: griffe.Object, match: re.Match, pkg: griffe.Module, pages: set[str]) -> str:
    """A role as a cross-reference when its target is on an API page, else as code."""
    short, name = match.groups()
    shown = f"`{name.rsplit('.', 1)[-1] if short else name}`"
    try:
        path = name if name.startswith("tsc.") else obj.resolve(name.split(".")[0]) + name[len(name.split(".")[0]):]
        target = pkg.modules_collection[path]
    except (griffe.NameResolutionError, KeyError):
        return shown
    module = target if target.is_module else target.module
    if module.path not in pages or any(part.startswith("_") for part in path.split(".")):
        return shown
    return f"[{shown}][{path}]"


def _add_parameters(obj: griffe.Object) -> None:
    """An ``Args:`` section from the signature, unless the docstring has one."""
    if obj.name == "__init__":
        return  # its class's entry has the table
    text = obj.docstring.value if obj.docstring is not None else ""
    init = obj.members.get("__init__") if obj.is_class else None
    prose = text + (" " + init.docstring.value if init is not None and not init.is_alias and init.docstring else "")
    if re.search(r"^(Args|Arguments|Parameters):", prose, flags=re.M):
        return
    names = [p.name for p in obj.parameters if p.name not in ("self", "cls")]
    if not names:
        return
    described = _field_descriptions(obj) if "dataclass" in obj.labels else {}
    clauses = OPTIONS._clauses(prose)
    lines = []
    for name in names:
        about = described.get(name) or OPTIONS._naming(clauses, name) or ""
        about = re.sub(r"^(``\w+``(\s*,\s*|\s+and\s+)?)+\s*:\s*", "", about).strip()  # its own name, as a label
        lines.append(f"    {name}: {about}".rstrip())
    block = "\n\nArgs:\n" + "\n".join(lines)
    if obj.docstring is None:
        obj.docstring = griffe.Docstring("", parent=obj, parser=_parser_of(obj))
    obj.docstring.value = text + block
    # the table shows a type where the signature has one; a parameter without is not a docs error
    obj.docstring.parser_options = {**(obj.docstring.parser_options or {}), "warn_missing_types": False}


def _field_descriptions(obj: griffe.Class) -> dict[str, str]:
    """A dataclass's field descriptions, as the configuration reference gives them."""
    try:
        cls = getattr(importlib.import_module(obj.module.path), obj.name)
    except (ImportError, AttributeError):
        return {}
    return OPTIONS.field_descriptions(cls) if dataclasses.is_dataclass(cls) else {}


def _parser_of(obj: griffe.Object):
    """The docstring parser the loader gave the nearest documented parent."""
    parent = obj.parent
    while parent is not None and parent.docstring is None:
        parent = parent.parent
    return parent.docstring.parser if parent is not None else "google"
