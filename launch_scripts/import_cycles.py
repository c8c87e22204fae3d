#!/usr/bin/env python3
"""Import circles between the modules of each crate under nodes/ (and msgs/).

A module uses another when its code outside `#[cfg(test)]` names it by `crate::<module>`
(or `super::<module>` from a submodule file). A circle is a strongly connected group of two
or more modules: no one of them can be read, tested or moved without the others. Prints
each group with one path round it, and exits 1 if there is any.

    python3 launch_scripts/import_cycles.py [--verbose]
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def strip_tests(text: str) -> str:
    """The text before the first `#[cfg(test)]` item (tests sit at the end of a file)."""
    m = re.search(r"^\s*#\[cfg\(test\)\]", text, re.M)
    return text if m is None else text[: m.start()]


def strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def crate_modules(src: Path) -> dict[str, str]:
    """Top-level module name -> its code (a folder module's files joined)."""
    modules: dict[str, str] = {}
    for f in sorted(src.rglob("*.rs")):
        rel = f.relative_to(src)
        if rel.parts[0] == "bin" or rel.name in ("lib.rs", "main.rs") and len(rel.parts) == 1:
            continue
        top = rel.parts[0].removesuffix(".rs")
        code = strip_comments(strip_tests(f.read_text()))
        if len(rel.parts) > 1:
            # super::x in a submodule file of folder module `top` names `top`'s sibling
            # only when the file sits directly under top/ and x is not its own sibling.
            code = re.sub(r"\bsuper::super::", "crate::", code) if len(rel.parts) == 3 else code
            siblings = {p.stem for p in (src / top).glob("*.rs")}
            code = re.sub(
                r"\bsuper::(\w+)",
                lambda m: m.group(0) if m.group(1) in siblings else f"crate::{top}::{m.group(1)}",
                code,
            )
        modules[top] = modules.get(top, "") + "\n" + code
    return modules


def uses(modules: dict[str, str]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, code in modules.items():
        for target in re.findall(r"\bcrate::(\w+)", code):
            if target in modules and target != name:
                graph[name].add(target)
        # `use crate::{a, b::c}` groups
        for group in re.findall(r"\bcrate::\{([^}]*)\}", code):
            for target in re.findall(r"(?:^|,)\s*(\w+)", group):
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return groups


def a_path_round(graph: dict[str, set[str]], group: list[str]) -> list[str]:
    """A shortest circle through the group's first module, staying inside the group."""
    start, inside = group[0], set(group)
    frontier, parent = [start], {start: None}
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & inside):
                if w == start:
                    path = [v]
                    while parent[path[-1]] is not None:
                        path.append(parent[path[-1]])
                    return list(reversed(path)) + [start]
                if w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    return group


def main() -> int:
    verbose = "--verbose" in sys.argv
    total = 0
    crates = sorted(p.parent for p in ROOT.glob("nodes/*/src")) + [ROOT / "msgs"]
    for crate in crates:
        src = crate / "src"
        if not src.is_dir():
            continue
        graph = uses(crate_modules(src))
        groups = strongly_connected(graph)
        total += len(groups)
        for group in groups:
            print(f"{crate.name}: {' -> '.join(a_path_round(graph, group))}  (group of {len(group)}: {', '.join(group)})")
        if verbose:
            for m in sorted(graph):
                print(f"  {crate.name}::{m} uses {', '.join(sorted(graph[m])) or '-'}")
    print(f"{total} import circle(s)")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
