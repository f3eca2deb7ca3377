#!/usr/bin/env python3
"""The import graph inside each crate (issue 33): file-level import cycles and the
imports that run up against the crate's layering. Reads the sources only (seconds).

A crate's layers are its top-level modules (`src/a.rs`, `src/a/`). An edge is a path a
file names (`crate::a::b`, `super::...`, `self::...`, in `use` or inline), resolved to
the file of the longest module prefix that exists. Not counted: a child naming its own
ancestors (`use super::*`: the parent declares the child, so that is the module tree,
not a dependency), the crate root, comments and doc links, and test code (`tests.rs`,
`tests/`, modules declared under `#[cfg(test)]`, and everything after a `#[cfg(test)]`
line).

Printed per crate: every file-level cycle (a strongly connected set of files), every
cycle of top-level modules, and the upward imports that close those: the edges a
depth-first search from the top layers finds running back up its path (taken out, the
modules would form layers). Exits non-zero when any
crate has a cycle.

    scripts/imports.py [CRATE_SRC_DIR ...]   (default: every workspace crate)
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CRATES = [
    "firmware/core/src",
    "firmware/wire/src",
    "firmware/report/src",
    "firmware/mavlink/src",
    "firmware/reconstruct/src",
    "firmware/src",
    "sim/src",
    "host/src",
    "host/sitl/src",
    "host/train/src",
    "tests/e2e/src",
    "tests/fuzz/src",
]

PATH = re.compile(r"\b(crate|super|self)((?:::\w+)+)")
USE_GROUP = re.compile(r"\buse\s+(crate|super|self)((?:::\w+)*)::\{([^;]*)\}", re.S)


def module_of(src: Path, f: Path) -> tuple:
    rel = f.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return tuple(parts)


def is_test_file(src: Path, f: Path) -> bool:
    parts = f.relative_to(src).parts
    return any(p in ("tests", "benches") for p in parts[:-1]) or f.name == "tests.rs"


def strip(text: str) -> str:
    # Test code after #[cfg(test)], then comments (doc links are comments).
    cut = re.search(r"^\s*#\[cfg\(test\)\]", text, re.M)
    if cut:
        text = text[: cut.start()]
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)


def resolve(base: tuple, root: str, rest: list) -> list:
    if root == "crate":
        path = []
    elif root == "self":
        path = list(base)
    else:
        path = list(base)
        while rest and rest[0] == "super":
            rest = rest[1:]
            path = path[:-1]
        path = path[:-1]
    return path + rest


def targets(src_mod: tuple, text: str, modules: set) -> set:
    found = set()
    paths = []
    for m in USE_GROUP.finditer(text):
        head = [p for p in m.group(2).split("::") if p]
        for item in re.split(r"[,\s]+", m.group(3)):
            item = item.split("::")[0].strip("{} ")
            if re.fullmatch(r"\w+", item or "") and item != "self":
                paths.append((m.group(1), head + [item]))
            paths.append((m.group(1), head))
    for m in PATH.finditer(text):
        paths.append((m.group(1), [p for p in m.group(2).split("::") if p]))
    for root, rest in paths:
        full = resolve(src_mod, root, rest)
        # The longest prefix that is a module of this crate.
        for n in range(len(full), 0, -1):
            if tuple(full[:n]) in modules:
                found.add(tuple(full[:n]))
                break
    return found


def sccs(nodes, edges):
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(comp)

    sys.setrecursionlimit(10000)
    for v in nodes:
        if v not in index:
            visit(v)
    return out


def back_edges(comp: set, edges: dict) -> set:
    """The edges a depth-first search of one cycle finds running back to a module on its
    path, starting from the modules the fewest others in it use (the top layers): the
    imports that, taken out, would let the modules form layers."""
    used_by = {v: sum(v in edges.get(u, ()) for u in comp) for v in comp}
    seen, path, back = set(), [], set()

    def visit(v):
        seen.add(v)
        path.append(v)
        for w in sorted(edges.get(v, ()) & comp, key=lambda w: (used_by[w], w)):
            if w in path:
                back.add((v, w))
            elif w not in seen:
                visit(w)
        path.pop()

    for v in sorted(comp, key=lambda v: (used_by[v], v)):
        if v not in seen:
            visit(v)
    return back


def name(m: tuple) -> str:
    return "::".join(m) or "(root)"


def test_modules(src: Path) -> set:
    """Modules declared under `#[cfg(test)]` (`#[cfg(test)] mod golden;`)."""
    out = set()
    for f in src.rglob("*.rs"):
        base = module_of(src, f)
        for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", f.read_text()):
            out.add(base + (m.group(1),))
    return out


def check(src: Path) -> int:
    files = {}
    tests = test_modules(src)
    for f in sorted(src.rglob("*.rs")):
        if is_test_file(src, f) or f.parent.name == "bin" or f.name == "main.rs":
            continue
        if module_of(src, f) in tests:
            continue
        files[module_of(src, f)] = f
    modules = set(files)
    edges = {}
    for m, f in files.items():
        t = targets(m, strip(f.read_text()), modules)
        edges[m] = {
            x for x in t if x != m and x and m[: len(x)] != x  # not self, root, ancestors
        }
    file_cycles = [sorted(c) for c in sccs(list(files), edges) if len(c) > 1]
    top = lambda m: m[:1]
    top_edges = {}
    for a, bs in edges.items():
        for b in bs:
            if top(a) != top(b) and top(a) and top(b):
                top_edges.setdefault(top(a), set()).add(top(b))
    tops = sorted({top(m) for m in files if m})
    folder_cycles = [set(c) for c in sccs(tops, top_edges) if len(c) > 1]
    back = set()
    for c in folder_cycles:
        back |= back_edges(c, top_edges)
    upward = sorted(
        (a, b) for a, bs in edges.items() for b in bs if (top(a), top(b)) in back
    )
    rel = src.relative_to(ROOT)
    print(f"{rel}: {len(files)} files, {len(file_cycles)} file cycles, "
          f"{len(folder_cycles)} module cycles, {len(upward)} upward imports")
    for c in file_cycles:
        print("  cycle: " + " -> ".join(name(m) for m in c))
    for c in folder_cycles:
        print("  modules on one cycle: " + ", ".join(sorted(name(m) for m in c)))
    for a, b in upward:
        print(f"  up: {name(a)} -> {name(b)}")
    return len(file_cycles) + len(folder_cycles)


def main() -> int:
    dirs = [Path(a).resolve() for a in sys.argv[1:]] or [ROOT / c for c in CRATES]
    bad = sum(check(d) for d in dirs if d.is_dir())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
