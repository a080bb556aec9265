"""Layering of the package: dynamics/ is the bottom (the only physics), nothing imports upwards.

Allowed edges (package -> packages it may import): dynamics -> (none); envs -> dynamics; identify -> dynamics;
wrappers -> dynamics, envs; baselines -> dynamics, envs, wrappers, identify; benchmarks -> anything. Checked on the
source (AST), imports inside functions included.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {
    "dynamics": set(),
    "envs": {"dynamics"},
    "identify": {"dynamics"},
    "wrappers": {"dynamics", "envs"},
    "baselines": {"dynamics", "envs", "wrappers", "identify"},  # the CLIs load calibrated params
}


def import_edges() -> set[tuple[str, str, str]]:
    edges = set()
    for pkg in ALLOWED:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(f.read_text(), str(f))
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module]
                for n in names:
                    parts = n.split(".")
                    if parts[0] == "sixdof" and len(parts) > 1 and parts[1] != pkg and parts[1] in ALLOWED:
                        edges.add((pkg, parts[1], str(f.relative_to(ROOT))))
    return edges


def test_no_upward_imports() -> None:
    bad = sorted(e for e in import_edges() if e[1] not in ALLOWED[e[0]])
    assert not bad, "upward imports: " + "; ".join(f"{f}: {a} -> {b}" for a, b, f in bad)


if __name__ == "__main__":  # print the graph (package -> imported packages)
    g: dict[str, set[str]] = {}
    for a, b, _ in import_edges():
        g.setdefault(a, set()).add(b)
    for a in ALLOWED:
        print(f"{a} -> {', '.join(sorted(g.get(a, set()))) or '(nothing)'}")
