#!/usr/bin/env python3
"""Import graph between the top-level modules of rust/sthr/src, and its cycles.

Every `use crate::X…` / `crate::X::…` path (grouped `use crate::{X::a, Y}` included) in a
top-level module's files is an edge from that module to X; names re-exported at the crate root
(`pub use scene::Scene` in lib.rs) count as their module, and `super::` at a top-level module's
own depth counts as the crate root. Comments (doc links included) are not references. Tests
(`#[cfg(test)]` items) are counted separately: the graph is printed without them, and the
test-only edges are listed after it.

Usage: python3 scripts/module_graph.py [SRC_DIR]   (default: rust/sthr/src)
Exit status 1 when the graph without tests has a cycle.
"""

import re
import sys
from collections import defaultdict
from pathlib import Path


def strip_comments(text: str) -> str:
    """Drop // and /* */ comments, keeping string literals and line numbers."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(text[i : j + 1])
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i : i + 4]):
            m = re.match(r"'(\\.|[^\\'])'", text[i : i + 4])
            out.append(m.group(0))
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def split_tests(text: str) -> tuple[str, str]:
    """(code, tests): the bodies of `#[cfg(test)]` items cut out of the code."""
    code, tests, pos = [], [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]", text):
        if m.start() < pos:
            continue
        brace = text.find("{", m.end())
        semi = text.find(";", m.end())
        if brace < 0 or (0 <= semi < brace):
            end = semi + 1
        else:
            depth, end = 0, brace
            while end < len(text):
                if text[end] == "{":
                    depth += 1
                elif text[end] == "}":
                    depth -= 1
                    if depth == 0:
                        end += 1
                        break
                end += 1
        code.append(text[pos : m.start()])
        code.append("\n" * text.count("\n", m.start(), end))
        tests.append("\n" * text[: m.start()].count("\n") + text[m.start() : end])
        pos = end
    code.append(text[pos:])
    return "".join(code), "".join(tests)


def use_targets(tree: str) -> list[str]:
    """First path segments of a `use` tree after `crate::` (`a::b`, `{a::b, c}`)."""
    tree = tree.strip()
    if tree.startswith("{") and tree.endswith("}"):
        inner, depth, part, parts = tree[1:-1], 0, "", []
        for ch in inner:
            if ch in "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            if ch == "," and depth == 0:
                parts.append(part)
                part = ""
            else:
                part += ch
        parts.append(part)
        return [p.strip().split("::")[0].split(" as ")[0].strip() for p in parts if p.strip()]
    return [tree.split("::")[0].split(" as ")[0].strip()]


def references(text: str, root_level: bool) -> list[tuple[str, int]]:
    """(first segment after crate::, line) for every crate path in `text`."""
    refs = []
    for m in re.finditer(r"\buse\s+(crate|super)\s*::\s*([^;]+);", text):
        if m.group(1) == "super" and (
            not root_level or text.count("{", 0, m.start()) != text.count("}", 0, m.start())
        ):
            continue  # `super` is the crate root only at a top-level module's own depth
        line = text.count("\n", 0, m.start()) + 1
        refs += [(t, line) for t in use_targets(m.group(2))]
    for m in re.finditer(r"\bcrate\s*::\s*([A-Za-z_][A-Za-z0-9_]*)\s*::", text):
        if re.search(r"\buse\s+[^;]*$", text[max(0, m.start() - 200) : m.start()]):
            continue  # inside a use tree, counted above
        refs.append((m.group(1), text.count("\n", 0, m.start()) + 1))
    return refs


def main() -> int:
    src = Path(sys.argv[1] if len(sys.argv) > 1 else "rust/sthr/src")
    lib = strip_comments((src / "lib.rs").read_text())
    modules = re.findall(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([a-z_][a-z0-9_]*)\s*;", lib, re.M)
    reexport = {}
    for m in re.finditer(r"\bpub\s+use\s+([a-z_][a-z0-9_]*)::([^;]+);", lib):
        for name in use_targets(m.group(2)) if m.group(2).strip().startswith("{") else [
            m.group(2).split("::")[-1].split(" as ")[-1].strip()
        ]:
            reexport[name.split("::")[-1]] = m.group(1)

    def files_of(mod: str) -> list[tuple[Path, bool]]:
        out = []
        for f in (src / f"{mod}.rs", src / mod / "mod.rs"):
            if f.exists():
                out.append((f, True))
        if (src / mod).is_dir():
            for f in sorted((src / mod).rglob("*.rs")):
                if f.name != "mod.rs" or f.parent != src / mod:
                    out.append((f, False))
        return out

    edges = {"code": defaultdict(dict), "test": defaultdict(dict)}
    for mod in modules:
        for f, root_level in files_of(mod):
            code, tests = split_tests(strip_comments(f.read_text()))
            for kind, text in (("code", code), ("test", tests)):
                for name, line in references(text, root_level):
                    target = name if name in modules else reexport.get(name)
                    if target is None or target == mod or name in ("self", "super", "*"):
                        continue
                    edges[kind][mod].setdefault(target, f"{f.relative_to(src)}:{line}")

    graph = {m: sorted(edges["code"][m]) for m in modules}
    print("Imports between the top-level modules of", src, "(tests excluded):")
    width = max(map(len, modules))
    for m in modules:
        print(f"  {m:<{width}} -> {', '.join(graph[m]) or '(none)'}")
    test_only = [
        (m, t, at)
        for m in modules
        for t, at in sorted(edges["test"][m].items())
        if t not in edges["code"][m]
    ]
    if test_only:
        print("Test-only imports:")
        for m, t, at in test_only:
            print(f"  {m} -> {t}  ({at})")

    def sccs(g: dict[str, list[str]]) -> list[list[str]]:
        index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

        def visit(v: str) -> None:
            index[v] = low[v] = counter[0]
            counter[0] += 1
            stack.append(v)
            on.add(v)
            for w in g.get(v, []):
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
                if len(comp) > 1:
                    out.append(sorted(comp))

        for v in g:
            if v not in index:
                visit(v)
        return out

    status = 0
    for kind, g in (
        ("tests excluded", graph),
        (
            "tests included",
            {m: sorted(set(graph[m]) | set(edges["test"][m])) for m in modules},
        ),
    ):
        cycles = sccs(g)
        if not cycles:
            print(f"No import cycles ({kind}).")
            continue
        if kind == "tests excluded":
            status = 1
        for comp in cycles:
            print(f"Cycle ({kind}): {' <-> '.join(comp)}")
            for m in comp:
                for t in g[m]:
                    if t in comp:
                        at = edges["code"][m].get(t) or edges["test"][m].get(t)
                        print(f"  {m} -> {t}  (first at {at})")
    return status


if __name__ == "__main__":
    sys.exit(main())
