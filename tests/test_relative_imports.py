"""robofish's own modules import each other relatively (``from .layout import Layout``), so that a
plain copy of the package under another name (the Python-backed FMU's private package) works without
rewriting.  Imports inside strings (docstrings, generated source, examples) are not statements and
stay absolute."""
import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def absolute_self_imports(source: str, name: str = "<source>") -> list[str]:
    """``file:line: statement`` of every import statement that names ``robofish`` absolutely."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            modules = [node.module or ""]
        elif isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        else:
            continue
        if any(m == "robofish" or m.startswith("robofish.") for m in modules):
            found.append(f"{name}:{node.lineno}: {ast.unparse(node)}")
    return found


def package_files() -> list[Path]:
    """Every module of the ``robofish`` namespace: the folders pyproject's package-dir maps."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    folders = sorted(set(cfg["tool"]["setuptools"]["package-dir"].values()))
    return [f for folder in folders for f in sorted((ROOT / folder).rglob("*.py")) if "__pycache__" not in f.parts]


def test_the_checker_sees_every_form_and_skips_strings():
    source = ('"""import robofish\nfrom robofish.layout import Layout"""\n'
              "import robofish\nimport robofish.blocks as b\nimport numpy, robofish.sims\n"
              "from robofish import units\nfrom robofish.framework import (\n    Block,\n)\n"
              "def f():\n    from robofish.codegen import c\n"
              "from . import units\nfrom ..framework import Block\nimport robofishing\nfrom robofish_fmu import x\n"
              "CODE = 'from robofish.integrators import raw_view'\n")
    assert [line.split(":")[1] for line in absolute_self_imports(source)] == ["3", "4", "5", "6", "7", "11"]


def test_package_modules_import_robofish_relatively():
    files = package_files()
    assert len(files) > 50 and any(f.name == "framework.py" for f in files)  # the walk found the package
    bad = [hit for f in files for hit in absolute_self_imports(f.read_text(encoding="utf-8"), str(f.relative_to(ROOT)))]
    assert not bad, "absolute robofish imports in package code (write them relatively):\n" + "\n".join(bad)



def test_every_package_folder_is_listed_for_installation():
    """A folder of modules missing from [tool.setuptools] packages is absent from a wheel (an editable
    install still finds it, so nothing else would notice)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    listed = set(cfg["packages"])
    for name, folder in cfg["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            assert ".".join((name, *rel)) in listed, f"{init.parent}: add {'.'.join((name, *rel))!r} to packages"

