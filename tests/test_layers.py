"""The package's layers: data flows one way, core <- study <- analysis <- presentation <- cli.

Every module under ``mjx_legs/`` is parsed (not imported) and each of its imports of
``mjx_legs`` (at module level, inside functions, under ``TYPE_CHECKING``) must go to its own
layer or a lower one. ``mjx_legs/__init__.py`` counts as core and imports no layer at all.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "mjx_legs"
LAYERS = ("core", "study", "analysis", "presentation", "cli")
RULE = "core <- study <- analysis <- presentation <- cli: a module imports its own layer or lower"


def module_name(path: pathlib.Path, root: pathlib.Path = PACKAGE) -> str:
    """``mjx_legs/study/run.py`` -> ``mjx_legs.study.run`` (a package: its ``__init__``'s name)."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> str | None:
    """The layer of a module ``mjx_legs.<layer>...``; None for ``mjx_legs`` itself."""
    parts = module.split(".")
    if len(parts) == 1:
        return None
    if parts[1] not in LAYERS:
        raise ValueError(f"mjx_legs.{parts[1]} is in no layer (layers: {', '.join(LAYERS)})")
    return parts[1]


def imports(path: pathlib.Path, root: pathlib.Path = PACKAGE) -> list[tuple[int, str, str]]:
    """(line, module, statement) of every import of mjx_legs in the file, wherever it is
    written: module level, in functions, relative (resolved), ``__import__("...")``;
    ``from mjx_legs import x`` names module x."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        text = ast.unparse(node) if isinstance(node, ast.Import | ast.ImportFrom) else ""
        if isinstance(node, ast.Import):
            out += [
                (node.lineno, a.name, text)
                for a in node.names
                if a.name.split(".")[0] == "mjx_legs"
            ]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:  # relative: resolve against the file's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([module] if module else []))
            if module.split(".")[0] != "mjx_legs":
                continue
            if module == "mjx_legs":  # from mjx_legs import cli, core, ...: each names a module
                out += [(node.lineno, f"mjx_legs.{a.name}", text) for a in node.names]
            else:
                out.append((node.lineno, module, text))
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "__import__":
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and str(arg.value).startswith("mjx_legs"):
                out.append((node.lineno, str(arg.value), ast.unparse(node)))
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def _where(path: pathlib.Path, line: int) -> str:
    return f"{path.relative_to(PACKAGE.parent)}:{line}"


def test_every_module_is_in_a_layer():
    for path in MODULES:
        name = module_name(path)
        if name != "mjx_legs":
            assert layer_of(name) in LAYERS, f"{path.relative_to(PACKAGE.parent)}: in no layer"
    # A module beside the layers (mjx_legs/foo.py) belongs to none of them.
    stray = [p.name for p in PACKAGE.glob("*.py") if p.stem not in ("__init__", "cli")]
    assert not stray, f"mjx_legs/{stray}: every module belongs to a layer ({RULE})"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_imports_go_to_the_same_or_a_lower_layer(path):
    name = module_name(path)
    problems = []
    for line, target, text in imports(path):
        if name == "mjx_legs":  # the package's __init__: counts as core, imports no layer
            problems.append(
                f"{_where(path, line)}: `{text}`: mjx_legs/__init__.py imports no layer"
            )
            continue
        to, mine = layer_of(target), layer_of(name)
        if to is not None and LAYERS.index(to) > LAYERS.index(mine):
            # (to None: ``import mjx_legs`` itself, e.g. for __version__, is below every layer)
            problems.append(
                f"{_where(path, line)}: `{text}`: layer {mine!r} may not import layer {to!r} "
                f"({RULE})"
            )
    assert not problems, "\n".join(problems)


def test_core_imports_nothing_above_core():
    bad = [
        f"{_where(path, line)}: `{text}`: core modules import only core (and not study, "
        "analysis, presentation or cli)"
        for path in sorted((PACKAGE / "core").rglob("*.py"))
        for line, target, text in imports(path)
        if layer_of(target) not in (None, "core")
    ]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_every_kind_of_import(tmp_path):
    """Module-level, in-function, relative, aliased and ``__import__`` imports are all found."""
    fake = tmp_path / "mjx_legs"
    (fake / "core").mkdir(parents=True)
    src = fake / "core" / "x.py"
    src.write_text(
        "import mjx_legs.study.run\n"
        "from mjx_legs import cli\n"
        "from mjx_legs.analysis import summary as s\n"
        "def f():\n"
        "    from ..presentation import report\n"
        "    from . import metrics\n"
        "    __import__('mjx_legs.presentation.video')\n"
    )
    found = [(m, text) for _, m, text in imports(src, fake)]
    assert found == [
        ("mjx_legs.study.run", "import mjx_legs.study.run"),
        ("mjx_legs.cli", "from mjx_legs import cli"),
        ("mjx_legs.analysis", "from mjx_legs.analysis import summary as s"),
        ("mjx_legs.presentation", "from ..presentation import report"),
        ("mjx_legs.core", "from . import metrics"),
        ("mjx_legs.presentation.video", "__import__('mjx_legs.presentation.video')"),
    ]
