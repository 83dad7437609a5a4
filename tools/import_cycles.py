#!/usr/bin/env python3
"""Import cycles between the modules of a crate: `tools/import_cycles.py core/src host/src ...`.

A module is one file. An edge a -> b means a's `use` or path names an item of b (`crate::x::y`,
`super::y`, `self::y`); a `pub use` re-export in a parent counts as well. Prints each strongly
connected group of more than one file; exits 1 when there is one."""
import os, re, sys


def modules(src):
    mods = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            path = os.path.join(root, f)
            rel = os.path.relpath(path, src)[:-3].split(os.sep)
            if rel[-1] in ("mod", "lib", "main"):
                rel = rel[:-1]
            mods[tuple(rel)] = path
    return mods


PATH = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+|::\{)")


def strip_tests(text):
    # Unit tests may use anything of their parent: they are not part of the module graph.
    i = text.find("#[cfg(test)]")
    return text if i < 0 else text[:i]


def targets(mod, text, mods):
    out = set()
    text = "\n".join(l for l in strip_tests(text).splitlines() if not l.lstrip().startswith("//"))
    for use in re.finditer(r"\buse\s+([^;]+);", text, re.S):
        for p in expand(use.group(1)):
            out.add(resolve(mod, p, mods))
    for m in PATH.finditer(text):
        if m.group(2) == "::{":
            continue
        out.add(resolve(mod, [m.group(1)] + m.group(2).split("::")[1:], mods))
    out.discard(None)
    out.discard(mod)
    return out


def expand(tree):
    """`a::{b, c::{d}}` -> [[a,b],[a,c,d]]."""
    tree = re.sub(r"\s+", "", tree)
    def go(prefix, s):
        res, depth, cur = [], 0, ""
        parts = []
        for ch in s:
            if ch == "{": depth += 1
            if ch == "}": depth -= 1
            if ch == "," and depth == 0:
                parts.append(cur); cur = ""
            else:
                cur += ch
        parts.append(cur)
        for p in parts:
            if not p:
                continue
            if "{" in p:
                head, rest = p.split("{", 1)
                res += go(prefix + [x for x in head.split("::") if x], rest[:-1])
            else:
                res.append(prefix + p.split(" as ")[0].split("::"))
        return res
    return go([], tree)


def resolve(mod, path, mods):
    if not path:
        return None
    head = path[0]
    if head == "crate":
        base, rest = (), path[1:]
    elif head == "super":
        base, rest = mod, path
        while rest and rest[0] == "super":
            base, rest = base[:-1], rest[1:]
    elif head == "self":
        base, rest = mod, path[1:]
    else:
        return None
    best = base if base in mods else None
    cur = base
    for seg in rest:
        cur = cur + (seg,)
        if cur in mods:
            best = cur
        else:
            break
    if best is None or best == mod or mod[: len(best)] == best:
        # An ancestor named only to reach a sibling (`super::x` where x is not a file) is not an
        # edge to the ancestor's own items unless the path stops there.
        if best is not None and best != mod and len(rest) >= 1 and best == base and base != mod:
            return best
        return None
    return best


def sccs(graph):
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)
    def strong(v):
        index[v] = low[v] = n[0]; n[0] += 1
        stack.append(v); on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v: break
            out.append(comp)
    for v in graph:
        if v not in index:
            strong(v)
    return [c for c in out if len(c) > 1]


def main():
    bad = 0
    for src in sys.argv[1:]:
        mods = modules(src)
        graph = {m: targets(m, open(p).read(), mods) for m, p in mods.items()}
        for comp in sccs(graph):
            bad += 1
            names = sorted(os.path.relpath(mods[m]) for m in comp)
            print(f"cycle in {src}: " + " <-> ".join(names))
            for m in comp:
                for t in sorted(graph[m] & set(comp)):
                    print(f"    {os.path.relpath(mods[m])} -> {os.path.relpath(mods[t])}")
    if not bad:
        print("no import cycles")
    sys.exit(1 if bad else 0)


main()
