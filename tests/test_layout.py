"""The package's layout holds: each subpackage imports only those docs/architecture.md
puts above it, and every module is named in that table."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pyhil

PKG = Path(pyhil.__file__).parent
ROOT = PKG.parent
ORDER = ["errors", "argtypes", "resources", "parallel", "controller", "can", "plant", "design", "rig", "report", "regress", "codegen",
         "tools", "cli"]


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_subpackages_import_only_lower_layers():
    bad = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG)
        own = rel.parts[0].removesuffix(".py")
        if own in ("__init__", "__main__"):
            continue
        assert own in ORDER, f"{rel}: subpackage {own!r} has no place in ORDER (docs/architecture.md)"
        here = ["pyhil", *rel.parts[:-1]]  # the importing module's package
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:  # from .x / from ..x: made absolute
                base = here[:len(here) - node.level + 1]
                names = [".".join([*base, *([node.module] if node.module else [])])]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            else:
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            for name in names:
                if not name.startswith("pyhil.") and name != "pyhil":
                    continue
                other = layer(name)
                if other in ("__init__", own):
                    continue
                assert other in ORDER, f"{rel} imports {name}: {other!r} has no place in ORDER"
                if ORDER.index(other) > ORDER.index(own):
                    bad.append(f"{rel} imports {name}")
    assert bad == []


def test_every_module_is_in_the_architecture_table():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `(pyhil(?:\.\w+)?)` \| ([^|]+) \|", doc, re.M)}
    missing = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG)
        if rel.name in ("__init__.py", "__main__.py"):
            continue
        pkg = "pyhil" if len(rel.parts) == 1 else f"pyhil.{rel.parts[0]}"
        if f"`{rel.stem}`" not in rows.get(pkg, ""):
            missing.append(str(rel))
    assert missing == []
    stale = [f"{pkg}.{m}" for pkg, cell in rows.items() for m in re.findall(r"`(\w+)`", cell.split("|")[0])
             if not ((PKG / pkg.removeprefix("pyhil").lstrip(".") / f"{m}.py").is_file()
                     or (PKG / pkg.removeprefix("pyhil").lstrip(".") / m).is_dir()
                     or (PKG / pkg.removeprefix("pyhil").lstrip(".") / f"{m}.dbc").is_file())]
    assert stale == [], "the table names modules that do not exist"
