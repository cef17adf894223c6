"""The configuration reference, generated when the docs are built.

A mkdocs hook (``hooks:`` in ``mkdocs.yml``) that adds the page
``reference/configuration.md``, made by :func:`options_markdown` from what the
code and the config folder hold at build time:

- every config group, found by walking ``conf/`` (any folder holding YAML files,
  ``hydra/launcher`` included) and the Hydra plug-ins that tsc registers (the
  ConfigStore entries with ``provider="tsc"``), with every option and its first
  comment sentence;
- every schema dataclass, found by walking ``TrainConfig``'s nested dataclass
  fields, the built-in domains' scenario schemas, the schemas stored in Hydra's
  ConfigStore under ``schema/`` (what option files extend) and the plug-ins' config
  dataclasses, with each field's name, type, default and description (its
  ``metadata={"help": ...}``, else the field's own comment, else the clause of the
  class docstring that names it, else a comment above it).

Nothing is listed by hand, so a new option, field or group appears by itself;
``tests/test_docs.py`` checks that it does.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap
from pathlib import Path
from typing import Any, Iterator

import yaml
from functools import lru_cache

PAGE = "reference/configuration.md"
_MISSING_VALUES = ("???",)


# --------------------------------------------------------------------------- groups


def config_groups(conf: Path) -> dict[str, list[Path]]:
    """Each config group under ``conf`` (a folder path such as ``hydra/launcher``) and
    its option files, sorted."""
    groups: dict[str, list[Path]] = {}
    for folder in sorted(p for p in conf.rglob("*") if p.is_dir()):
        files = sorted(folder.glob("*.yaml")) + sorted(folder.glob("*.yml"))
        if files:
            groups[folder.relative_to(conf).as_posix()] = files
    return groups


def first_comment(path: Path) -> str:
    """The first sentence of a YAML file's first comment block (Hydra directives such
    as ``# @package`` and indented example lines skipped), or ``""``."""
    block: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            text = stripped[1:]
            if text.strip().startswith("@"):
                continue
            if text.startswith("   ") or not text.strip():  # an example command, or a blank comment line
                if block:
                    break
                continue
            block.append(text.strip())
        elif block:
            break
    return first_sentence(" ".join(block))


_ABBREVIATIONS = ("e.g", "i.e", "et al", "cf", "vs")


def _ends_sentence(text: str, i: int) -> bool:
    """Whether the ``.`` at ``text[i]`` ends a sentence (not ``e.g.``, ``et al.``)."""
    return text[i] == "." and text[i + 1:i + 2] in (" ", "") and not text[:i].endswith(_ABBREVIATIONS)


def first_sentence(text: str) -> str:
    end = next((i for i in range(len(text)) if _ends_sentence(text, i)), None)
    return text if end is None else text[:end + 1]


def default_options(conf: Path) -> dict[str, str]:
    """The option each group takes by default (``conf/config.yaml``'s defaults list)."""
    main = conf / "config.yaml"
    if not main.is_file():
        return {}
    defaults = (yaml.safe_load(main.read_text(encoding="utf-8")) or {}).get("defaults", [])
    chosen = {}
    for entry in defaults:
        if isinstance(entry, dict):
            for group, option in entry.items():
                chosen[str(group).removeprefix("override ").strip("/")] = str(option)
    return chosen


def option_settings(path: Path, limit: int = 90) -> str:
    """What an option file sets, in brief (``name: util, beta: 0.95``)."""
    raw = _load(path)
    if not isinstance(raw, dict):
        return ""
    parts = []
    for key, value in raw.items():
        if key == "defaults":
            continue
        shown = "{…}" if isinstance(value, dict) else yaml.safe_dump(value, default_flow_style=True).strip()
        shown = shown.removesuffix("\n...").removesuffix("...").strip()
        parts.append(f"{key}: {shown}")
    text = ", ".join(parts)
    return text if len(text) <= limit else text[: limit - 1].rstrip(", ") + "…"


def plugin_options() -> dict[str, list[tuple[str, type | None]]]:
    """Options that tsc's Hydra plug-ins store in the ConfigStore (``provider="tsc"``),
    by group, with their config dataclass."""
    import importlib
    import pkgutil

    import hydra_plugins
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    for module in pkgutil.walk_packages(hydra_plugins.__path__, "hydra_plugins."):
        if module.name.startswith("hydra_plugins.tsc_"):
            importlib.import_module(module.name)
    found: dict[str, list[tuple[str, type | None]]] = {}

    def walk(node: dict, group: str) -> None:
        for name, entry in sorted(node.items()):
            if isinstance(entry, dict):
                walk(entry, f"{group}/{name}" if group else name)
            elif getattr(entry, "provider", None) == "tsc":
                cls = OmegaConf.get_type(entry.node)
                found.setdefault(group, []).append((name.removesuffix(".yaml"),
                                                    cls if dataclasses.is_dataclass(cls) else None))

    walk(ConfigStore.instance().repo, "")
    return found


# --------------------------------------------------------------------------- schemas


def schemas() -> list[tuple[str, type, str]]:
    """``(prefix, dataclass, where)`` for every schema: ``TrainConfig`` and its nested
    dataclass fields (whatever class a field's default is), each built-in domain's
    scenario schema, and the plug-ins' config dataclasses."""
    from tsc.config import TrainConfig
    from tsc.domains import builtin_domains

    found: list[tuple[str, type, str]] = []
    seen: set[tuple[str, type]] = set()

    def add(prefix: str, cls: type, where: str) -> None:
        if (prefix, cls) in seen:
            return
        seen.add((prefix, cls))
        found.append((prefix, cls, where))
        for f in dataclasses.fields(cls):
            nested = nested_dataclass(f)
            if nested is not None:
                add(f"{prefix}{f.name}.", nested, where)

    add("", TrainConfig, "the composed config (`conf/config.yaml`)")
    for domain in builtin_domains():
        add("scenario.", domain.schema, f"`scenario` files of `kind: {domain.kind}`")
    for path, cls in stored_schemas():
        group = path.split("/")[1] if "/" in path else path
        add(f"{group}.", cls, f"the options that extend `{path}`")
    for group, options in plugin_options().items():
        for name, cls in options:
            if cls is not None:
                add(group.replace("/", ".") + ".", cls, f"`{group}={name}`")
    return found


def stored_schemas() -> list[tuple[str, type]]:
    """The dataclasses tsc stores in Hydra's ConfigStore under ``schema/`` (what the
    option files of a group extend, e.g. ``schema/oracle``, ``schema/scenario/lunar``),
    as ``(path, class)``."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from tsc.configstore import register_configs

    register_configs()
    found = []

    def walk(node: dict, path: str) -> None:
        for name, entry in sorted(node.items()):
            if isinstance(entry, dict):
                walk(entry, f"{path}/{name}")
            else:
                cls = OmegaConf.get_type(entry.node)
                if dataclasses.is_dataclass(cls) and cls.__module__.split(".")[0] == "tsc":  # not one stored in passing
                    found.append((f"{path}/{name.removesuffix('.yaml')}", cls))

    walk(ConfigStore.instance().repo.get("schema", {}), "schema")
    return found


def nested_dataclass(f: dataclasses.Field) -> type | None:
    """The dataclass a field holds, from its default (or default factory)."""
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        try:
            value = f.default_factory()
        except Exception:  # a factory that needs arguments says nothing about the type
            return None
    else:
        return None
    return type(value) if dataclasses.is_dataclass(value) and not isinstance(value, type) else None


def default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        try:
            value = f.default_factory()
        except Exception:
            return "(computed)"
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return f"see `{type(value).__name__}`"
    if isinstance(value, str) and value in _MISSING_VALUES:
        return "required"
    if value is None:
        return "`null`"
    return f"`{yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}`"


def type_text(f: dataclasses.Field) -> str:
    kind = f.type if isinstance(f.type, str) else f.type.__name__ if isinstance(f.type, type) else str(f.type)
    return f"`{kind.replace('typing.', '')}`"


def field_descriptions(cls: type) -> dict[str, str]:
    """Each field's description: its ``help`` metadata
    (``dataclasses.field(metadata={"help": ...})``), else its own trailing comment,
    else the clause of the class docstring (or of any comment in the class) that
    names it in backticks, else the comment block right above it. An inherited field
    gets its class's, else the clause of this class's docstring that names it."""
    out: dict[str, str] = {}
    for base in reversed([c for c in cls.__mro__ if dataclasses.is_dataclass(c)]):
        out.update({name: text for name, text in _own_descriptions(base).items() if text or name not in out})
    clauses = _clauses(inspect.getdoc(cls) or "")
    for f in dataclasses.fields(cls):
        out[f.name] = f.metadata.get("help") or out.get(f.name) or _naming(clauses, f.name) or ""
    return out


def _naming(clauses: list[str], name: str) -> str | None:
    """The first clause that names ``name`` in backticks."""
    return next((c for c in clauses if re.search(rf"``{re.escape(name)}``|`{re.escape(name)}`", c)), None)


def _own_descriptions(cls: type) -> dict[str, str]:
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    tree = ast.parse(source).body[0]
    clauses = _clauses(inspect.getdoc(cls) or "")
    comment_blocks: list[tuple[int, str]] = []  # (line of the field below it, text)
    trailing: dict[str, str] = {}
    above: dict[str, str] = {}
    for node in getattr(tree, "body", []):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        name, row = node.target.id, node.lineno - 1
        comment = _trailing_comment(lines[row])
        if comment:
            trailing[name] = comment
        block, k = [], row - 1
        while k >= 0 and lines[k].strip().startswith("#"):
            block.insert(0, lines[k].strip()[1:].strip())
            k -= 1
        if block:
            above[name] = " ".join(block)
            comment_blocks.append((row, above[name]))
    clauses += [c for _, text in comment_blocks for c in _clauses(text)]
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in cls.__dict__.get("__annotations__", {}):
            continue
        text = trailing.get(f.name) or _naming(clauses, f.name) or above.get(f.name) or ""
        out[f.name] = text
    return out


def _trailing_comment(line: str) -> str:
    """The ``# comment`` ending a line of code (not a ``#`` inside a string)."""
    quote = None
    for i, char in enumerate(line):
        if quote:
            if char == quote:
                quote = None
        elif char in "\"'":
            quote = char
        elif char == "#":
            return line[i + 1:].strip()
    return ""


def _sentences(text: str) -> list[str]:
    text = " ".join(text.split())
    out, start = [], 0
    for i in range(len(text)):
        if _ends_sentence(text, i):
            out.append(text[start:i + 1])
            start = i + 1
    out.append(text[start:])
    return [s.strip() for s in out if s.strip()]


def _clauses(text: str) -> list[str]:
    """A text's clauses: split at ``;`` and at sentence ends, outside parentheses."""
    text = " ".join(text.split())
    out, depth, start = [], 0, 0
    for i, char in enumerate(text):
        depth += {"(": 1, "[": 1, ")": -1, "]": -1}.get(char, 0)
        end = char == ";" or _ends_sentence(text, i)
        if depth == 0 and end:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [c.strip() for c in out if c.strip()]


# --------------------------------------------------------------------------- the page


def class_summary(cls: type) -> str:
    """The first sentence of a class's own docstring (not the one dataclasses write)."""
    doc = cls.__dict__.get("__doc__") or ""
    if doc.startswith(cls.__name__ + "("):
        return ""
    return first_sentence(" ".join(doc.split()))


def plugin_summary(group: str, name: str, cls: type | None) -> str:
    """A plug-in option's description: its config class's docstring, else the sentence
    of its module's docstring that names ``group=name``."""
    if cls is None:
        return ""
    own = class_summary(cls)
    if own:
        return own
    module_doc = inspect.getmodule(cls).__doc__ or ""
    return next((c for c in _sentences(module_doc) if f"{group}={name}" in c), "")


def yaml_comments(path: Path) -> dict[str, str]:
    """The comments ending a YAML file's top-level ``key: value  # comment`` lines."""
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        match = re.match(r"^([A-Za-z_][\w]*):.*?\s#\s*(.+)$", line)
        if match:
            out[match.group(1)] = match.group(2).strip()
    return out


@lru_cache(maxsize=None)
def _load(path: Path):
    return yaml.safe_load(path.read_text(encoding="utf-8")) or {}


def values_in_group(files: list[Path], key: str) -> list[str]:
    """The values the option files of a group give ``key``, in order, once each."""
    seen: list[str] = []
    for path in files:
        raw = _load(path)
        if isinstance(raw, dict) and key in raw and not isinstance(raw[key], (dict, list)):
            value = str(raw[key])
            if value not in seen:
                seen.append(value)
    return seen


def _clean(text: str) -> str:
    """Docstring markup to Markdown, safe inside a table cell."""
    text = re.sub(r":(?:class|func|mod|data|meth|attr):`~?([^`]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    text = re.sub(r"\s*\(SPEC[^)]*\)", "", text)  # references to a document outside the repository
    parts = re.split(r"(`[^`]*`)", text)  # a table cell splits at | outside code spans only
    return "".join(p if p.startswith("`") else p.replace("|", "\\|") for p in parts).strip()


def _table(header: list[str], rows: Iterator[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return out


def options_markdown(root: str | Path) -> str:
    """The configuration reference page for the checkout at ``root``."""
    root = Path(root)
    conf = root / "conf"
    chosen = default_options(conf)
    lines = [
        "# Configuration reference",
        "",
        "Generated from `conf/` and the config schemas each time the docs are built, so it",
        "lists every option and every field there is. Choose an option on the command line",
        "with `group=option` (`+experiment=table1` for a preset), set a field with",
        "`field=value` (`heuristic.beta=0.9`).",
        "",
        "## Config groups",
        "",
        "The groups of `conf/` and the options tsc's own Hydra plug-ins add. Hydra's plug-ins",
        "add theirs when installed (`hydra/launcher=joblib`, `submitit_local`, `submitit_slurm`,",
        "`ray`: see [Sweeps](../sweeps.md#other-launchers)).",
        "",
    ]
    all_groups = config_groups(conf)
    groups = {name: [(p.stem, first_comment(p), option_settings(p)) for p in files]
              for name, files in all_groups.items()}
    for group, options in plugin_options().items():
        for name, cls in options:
            doc = plugin_summary(group, name, cls)
            groups.setdefault(group, []).append((name, f"{doc} (a tsc Hydra plug-in)".strip(), ""))
    for group in sorted(groups):
        default = chosen.get(group)
        lines += [f"### `{group}`", ""]
        if default:
            lines += [f"Default: `{default}`.", ""]
        rows = ([f"`{name}`", _clean(text), _clean(f"`{sets}`") if sets else ""]
                for name, text, sets in sorted(groups[group]))
        lines += _table(["option", "what it is", "sets"], rows) + [""]
    lines += ["## Fields", ""]
    for prefix, cls, where in schemas():
        descriptions = field_descriptions(cls)
        if not prefix and (conf / "config.yaml").is_file():
            for key, comment in yaml_comments(conf / "config.yaml").items():
                descriptions[key] = descriptions.get(key) or comment
        options = all_groups.get(prefix.rstrip(".").replace(".", "/"), []) if prefix else []
        for f in dataclasses.fields(cls):
            values = values_in_group(options, f.name)
            if not descriptions.get(f.name) and 1 < len(values) < len(options):  # a choice, not a per-file label
                descriptions[f.name] = f"in `conf/{prefix.rstrip('.')}/`: " + ", ".join(f"`{v}`" for v in values)
        title = f"`{prefix.rstrip('.')}`: `{cls.__name__}`" if prefix else f"Top level: `{cls.__name__}`"
        doc = class_summary(cls)
        lines += [f"### {title}", "", f"Module `{cls.__module__}`; set in {where}."]
        if doc:
            lines += ["", _clean(doc).replace("\\|", "|")]
        lines.append("")
        rows = ([f"`{prefix}{f.name}`", type_text(f), default_text(f), _clean(descriptions.get(f.name, ""))]
                for f in dataclasses.fields(cls) if not f.name.startswith("_"))
        lines += _table(["field", "type", "default", "meaning"], rows) + [""]
    return "\n".join(lines)


def on_files(files, config):
    """mkdocs hook: add the generated page to the site."""
    from mkdocs.structure.files import File

    root = Path(config.config_file_path).resolve().parent
    files.append(File.generated(config, PAGE, content=options_markdown(root)))
    return files
