"""Every public module, class, function and method of the package has a docstring."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "timesim"


def public_without_docstring():
    missing = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent)
        tree = ast.parse(path.read_text())
        if path.name != "__main__.py" and not ast.get_docstring(tree):
            missing.append(f"{rel}: module")
        for node in tree.body:
            if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) or node.name[0] == "_":
                continue
            if not ast.get_docstring(node):
                missing.append(f"{rel}: {node.name}")
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, ast.FunctionDef) and not item.name.startswith("_") \
                            and not ast.get_docstring(item):
                        missing.append(f"{rel}: {node.name}.{item.name}")
    return missing


def test_every_public_name_has_a_docstring():
    missing = public_without_docstring()
    assert not missing, f"{len(missing)} without a docstring:\n" + "\n".join(missing)
