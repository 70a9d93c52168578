"""The package's layers: imports point only downwards and form no cycle (read from the source
with ``ast``, so a lazy import inside a function counts too)."""

from __future__ import annotations

import ast
from pathlib import Path

import jaxgran

PACKAGE = Path(jaxgran.__file__).parent
# lowest first; a module may import its own layer and those before it
LAYERS = ("core", "geometry", "analysis", "transport", "mechanics", "setup", "io", "run", "fit", "cli")
RANK = {"core": 0, "geometry": 1, "analysis": 1, "transport": 2, "mechanics": 3, "setup": 4, "io": 5,
        "run": 6, "fit": 7, "cli": 8}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, name: str | None = None) -> set[str]:
    """jaxgran modules (or packages) that ``path`` (module ``name``) imports, as absolute
    dotted names."""
    name = name or _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "jaxgran"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "jaxgran":
                continue
            for a in node.names:  # `from pkg import module` imports the module
                sub = f"{mod}.{a.name}"
                out.add(sub if (PACKAGE.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                        or (PACKAGE.parent / Path(*sub.split("."))).is_dir() else mod)
    return out


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_module_sits_in_a_layer():
    for module in _graph():
        assert module == "jaxgran" or _layer(module) in RANK, f"{module} is in no layer of {LAYERS}"


def test_imports_point_only_downwards():
    bad = []
    for module, imported in _graph().items():
        if module == "jaxgran":  # the curated public API re-exports from every layer
            continue
        for target in imported:
            if target == "jaxgran":  # the public API: only the command line sits above it
                if module != "jaxgran.cli":
                    bad.append(f"{module} imports the package root")
            elif RANK[_layer(target)] > RANK[_layer(module)]:
                bad.append(f"{module} ({_layer(module)}) imports {target} ({_layer(target)})")
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    full = _graph()
    graph = {m: {t for t in ts if t in full} for m, ts in full.items()}
    state: dict[str, int] = {}  # 1 = on the path, 2 = done

    def visit(m, path):
        state[m] = 1
        for t in graph.get(m, ()):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(t):] + [t]))
            if t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])


def test_the_checker_sees_a_violation(tmp_path):
    """The import reader resolves relative imports, so a wrong one would be caught."""
    core = PACKAGE / "core" / "grid.py"
    assert "jaxgran.core.errors" in _imports(core)
    fake = tmp_path / "x.py"
    fake.write_text("from ..run import driver\nfrom .grid import Grid\n")
    assert _imports(fake, "jaxgran.core.x") == {"jaxgran.run.driver", "jaxgran.core.grid"}
