#!/usr/bin/env python3
"""Functions longer than a limit: `tools/long_functions.py [--max N] DIR...` (default 120 lines).

Counts from the `fn` line to its closing brace at the same indentation, in every `.rs` file
under each DIR. Prints each one over the limit; exits 1 when there is one."""
import os
import re
import sys

FN = re.compile(r"^(\s*)(pub(\([a-z]+\))? )?(const )?(async )?(unsafe )?fn (\w+)")


def long_functions(path, limit):
    lines = open(path).read().split("\n")
    i = 0
    while i < len(lines):
        m = FN.match(lines[i])
        if m:
            indent, j = m.group(1), i
            while j < len(lines) and not lines[j].rstrip().endswith(("{", ";")):
                j += 1
            if j < len(lines) and lines[j].rstrip().endswith("{"):
                k = j + 1
                while k < len(lines) and lines[k].rstrip() != indent + "}":
                    k += 1
                n = k - i + 1
                if n > limit:
                    yield n, i + 1, m.group(7)
        i += 1


def main():
    args = sys.argv[1:]
    limit = 120
    if args[:1] == ["--max"]:
        limit, args = int(args[1]), args[2:]
    bad = 0
    for root in args:
        for d, _, files in os.walk(root):
            for f in sorted(files):
                if f.endswith(".rs"):
                    p = os.path.join(d, f)
                    for n, line, name in long_functions(p, limit):
                        bad += 1
                        print(f"{p}:{line}: fn {name} is {n} lines (at most {limit})")
    if not bad:
        print(f"no function over {limit} lines")
    sys.exit(1 if bad else 0)


main()
