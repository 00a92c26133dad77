#!/usr/bin/python3
"""Every rendered figure in README.md and docs/: where it comes from and whether it still matches.

A rendered table sits between two markers in a Markdown file, the first naming it and the command
that prints it from committed raw results (run from the repository root, no shell):

    <!-- figure NAME: python3 scripts/some_table.py docs/results/... -->
    | ... |
    <!-- /figure -->

A file written whole by a script (such as a `tables.md` beside an evaluation's results) is listed
in GENERATED below with the command that prints it.

usage: python3 scripts/figures.py list            each figure, its file, its sources, its command;
                                                  then the Markdown tables outside any figure
       python3 scripts/figures.py check [--strict] renders every figure and compares; exit 1 when
                                                  one differs (or, with --strict, when a table has
                                                  no rendering at all)
       python3 scripts/figures.py update          rewrites every marked block from its rendering
"""
import glob
import os
import re
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The markers may be indented (a table inside a list item): the body is then compared without that
# indent, and written back with it.
BEGIN = re.compile(r"^( *)<!-- figure ([A-Za-z0-9_.-]+): (.+?) -->\s*$")
END = "<!-- /figure -->"

# Files written whole by a script: path -> the command that prints the same text.
GENERATED = {
    "docs/eval/crossview/tables.md":
        "python3 scripts/crossview_table.py docs/eval/crossview --stdout",
}
for _d in ["outdoor", "indoor", "autzen", "issue8-outdoor", "issue8-indoor", "issue8-autzen"]:
    GENERATED[f"docs/eval/{_d}/tables.md"] = \
        f"python3 scripts/plot_eval.py docs/eval/{_d}/results.json --tables-only"


def markdown_files():
    """README.md and every Markdown file under docs/, relative to the root, sorted."""
    files = ["README.md", "server/README.md"]
    files += sorted(os.path.relpath(p, ROOT)
                    for p in glob.glob(os.path.join(ROOT, "docs", "**", "*.md"), recursive=True))
    return [f for f in files if os.path.exists(os.path.join(ROOT, f))]


def blocks(path):
    """The file's lines and, for each figure in it, (name, command, marker line index, end marker
    line index, body lines without the marker's indent, indent)."""
    with open(os.path.join(ROOT, path)) as f:
        lines = f.read().split("\n")
    out = []
    i = 0
    while i < len(lines):
        m = BEGIN.match(lines[i])
        if m:
            j = i + 1
            while j < len(lines) and lines[j].strip() != END:
                j += 1
            if j == len(lines):
                raise SystemExit(f"figures: {path}:{i + 1}: figure {m.group(1)} has no {END}")
            ind = m.group(1)
            body = [l[len(ind):] if l.startswith(ind) else l for l in lines[i + 1:j]]
            out.append((m.group(2), m.group(3), i, j, body, ind))
            i = j
        i += 1
    return lines, out


def sources(command):
    """The committed paths a command names (its arguments that exist, scripts included)."""
    return [a for a in shlex.split(command)[1:] if os.path.exists(os.path.join(ROOT, a))
            or glob.glob(os.path.join(ROOT, a))]


def render(command):
    """The command's standard output, without trailing blank lines; raises on failure."""
    args = shlex.split(command)
    if args and args[0] == "python3":  # the interpreter that runs this script (scripts/figures.sh)
        args[0] = sys.executable
    expanded = []
    for a in args:  # globs are expanded here, since there is no shell
        hits = sorted(glob.glob(os.path.join(ROOT, a))) if any(c in a for c in "*?[") else []
        expanded += [os.path.relpath(h, ROOT) for h in hits] or [a]
    p = subprocess.run(expanded, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"`{command}` exited {p.returncode}: {p.stderr.strip()[-400:]}")
    return p.stdout.rstrip("\n").split("\n")


def table_starts_outside(lines, spans):
    """Line indexes where a Markdown table starts outside every span (begin, end) and outside
    code fences."""
    starts = []
    fence = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            fence = not fence
        if fence or any(b <= i <= e for b, e in spans):
            continue
        if line.lstrip().startswith("|") and (i == 0 or not lines[i - 1].lstrip().startswith("|")):
            starts.append(i)
    return starts


def main(argv):
    mode = argv[1] if len(argv) > 1 else "list"
    strict = "--strict" in argv[2:]
    if mode not in ("list", "check", "update"):
        print(__doc__, file=sys.stderr)
        return 2
    failures = 0
    rendered = 0
    unrendered = []
    for path in markdown_files():
        lines, figs = blocks(path)
        spans = [(f[2], f[3]) for f in figs]
        if path in GENERATED:
            figs_here = [(os.path.basename(os.path.dirname(path)) + "/tables.md",
                          GENERATED[path], -1, len(lines), lines, "")]
        else:
            figs_here = figs
            unrendered += [(path, s + 1) for s in table_starts_outside(lines, spans)]
        new_lines = list(lines)
        for name, command, b, e, body, ind in reversed(figs_here):
            rendered += 1
            if mode == "list":
                print(f"{name}\n  in:      {path}" + (f":{b + 2}" if b >= 0 else "") +
                      f"\n  from:    {', '.join(sources(command)) or '-'}\n  command: {command}")
                continue
            try:
                got = render(command)
            except RuntimeError as err:
                print(f"FAIL {name} ({path}): {err}")
                failures += 1
                continue
            want = [l.rstrip() for l in body]
            while want and not want[-1]:
                want.pop()
            if [l.rstrip() for l in got] == want:
                if mode == "check":
                    print(f"ok   {name} ({path})")
                continue
            if mode == "update":
                if b < 0:
                    new_lines = got + [""]
                else:
                    new_lines[b + 1:e] = [ind + l if l else l for l in got]
                print(f"updated {name} ({path})")
            else:
                diff = next(i for i in range(max(len(got), len(want)))
                            if i >= len(got) or i >= len(want) or got[i].rstrip() != want[i])
                print(f"DIFF {name} ({path}), first at its line {diff + 1}:\n"
                      f"  file:     {want[diff] if diff < len(want) else '(end)'}\n"
                      f"  rendered: {got[diff] if diff < len(got) else '(end)'}")
                failures += 1
        if mode == "update" and new_lines != lines:
            with open(os.path.join(ROOT, path), "w") as f:
                f.write("\n".join(new_lines))
    print(f"\nfigures: {rendered} rendered, {failures} differing or failing; {len(unrendered)} "
          "Markdown tables have no rendering from committed results" +
          (":" if mode == "list" else " (`figures.sh list` names them)"))
    if mode == "list":
        for path, line in unrendered:
            print(f"  {path}:{line}")
    if mode == "check" and strict and unrendered:
        failures += len(unrendered)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
