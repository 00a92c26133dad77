#!/usr/bin/env python3
"""Functions longer than a limit in the product's C++ (core/, server/, client/, proto/, net/, tools/).

    python3 scripts/long_functions.py            lists them, longest first
    python3 scripts/long_functions.py check      the same, and fails (exit 1) when any of them
                                                 has no "// Stays whole: REASON" comment directly
                                                 above its definition

A function is counted from the line of its opening brace to the line of its closing one, lambdas
inside it included. The source is read with comments and string literals blanked, braces matched;
a brace at namespace scope after a parenthesised head opens a function. The limit is the style
rule's "about 80 lines"; a longer one says in that comment why it is not cut into named steps.
"""
import glob
import os
import re
import sys

LIMIT = 80
ROOTS = ["core", "server", "client", "proto", "net", "tools"]
MARK = "Stays whole:"


def blank(src):
    """`src` with comments and string/char literals emptied, newlines kept."""
    out, i, n = [], 0, len(src)
    while i < n:
        if src.startswith("//", i):
            j = src.find("\n", i)
            i = n if j < 0 else j
            continue
        if src.startswith("/*", i):
            j = src.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("\n" * src.count("\n", i, j))
            i = j
            continue
        raw = re.match(r'R"([^(\s]*)\(', src[i:i + 20]) if src[i] == "R" else None
        if raw and (i == 0 or not (src[i - 1].isalnum() or src[i - 1] == "_")):
            end = ")" + raw.group(1) + '"'
            j = src.find(end, i)
            j = n if j < 0 else j + len(end)
            out.append('""' + "\n" * src.count("\n", i, j))
            i = j
            continue
        c = src[i]
        if c in "\"'":
            j = i + 1
            while j < n and src[j] != c:
                j += 2 if src[j] == "\\" else 1
            out.append(c + c)
            i = j + 1
            continue
        out.append(c)
        i += 1
    return "".join(out)


def functions(path):
    """(first line, lines, name) of every function defined at namespace scope in `path`."""
    text = open(path, encoding="utf-8").read()
    s = blank(text)
    stack, found, last, line = [], [], 0, 1
    for i, c in enumerate(s):
        if c == "\n":
            line += 1
        elif c == "{":
            head = " ".join(s[last:i].split())
            kind = "block"
            if all(k == "ns" for k, _, _ in stack):
                if re.search(r"\bnamespace\b", head) or head.startswith("extern"):
                    kind = "ns"
                elif re.match(r"^(template\s*<.*>\s*)?(struct|class|enum|union)\b", head):
                    kind = "type"
                elif "(" in head and not head.endswith("="):
                    kind = "fn"
            stack.append((kind, line, head))
            last = i + 1
        elif c == "}":
            if stack:
                kind, first, head = stack.pop()
                if kind == "fn":
                    names = re.findall(r"([\w:~]+)\s*\(", head)
                    found.append((first, line - first + 1, names[0] if names else "?"))
            last = i + 1
        elif c == ";":
            last = i + 1
    return text.split("\n"), found


def justified(lines, first):
    """True when the comment block directly above the definition starting near `first` says why."""
    j = first - 1  # the brace's line, 1-based; walk up over the signature to the comment block
    while j > 0 and not lines[j - 1].lstrip().startswith("//") and lines[j - 1].strip():
        j -= 1
    while j > 0 and lines[j - 1].lstrip().startswith("//"):
        if MARK in lines[j - 1]:
            return True
        j -= 1
    return False


def main():
    check = len(sys.argv) > 1 and sys.argv[1] == "check"
    os.chdir(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    rows = []
    for root in ROOTS:
        for path in sorted(glob.glob(root + "/**/*.cc", recursive=True)):
            lines, found = functions(path)
            for first, n, name in found:
                if n > LIMIT:
                    rows.append((n, path, first, name, justified(lines, first)))
    rows.sort(reverse=True)
    bad = [r for r in rows if not r[4]]
    for n, path, first, name, ok in rows:
        print(f"{n:4d}  {path}:{first}  {name}{'  (stays whole: its comment says why)' if ok else ''}")
    if check and bad:
        print(f"long_functions.py: {len(bad)} function(s) over {LIMIT} lines without a "
              f"'// {MARK} REASON' comment", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
