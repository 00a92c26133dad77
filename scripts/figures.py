#!/usr/bin/python3
"""Every table in README.md and docs/: the rendered ones and their sources, the reference ones.

A rendered table sits between two markers in a Markdown file, the first naming it and the command
that prints it from committed raw results (run from the repository root, no shell):

    <!-- figure NAME: python3 scripts/some_table.py docs/results/... -->
    | ... |
    <!-- /figure -->

A file written whole by a script (such as a `tables.md` beside an evaluation's results) is listed
in GENERATED below with the command that prints it.

A table that measures nothing (definitions, flags, an error contract, what a test tries) is marked
on the line right before it, optionally naming the columns that hold settings:

    <!-- table: reference -->
    <!-- table: reference; settings: COLUMN, COLUMN -->

`check` fails when a reference table quotes a measured figure: a number with a unit of time, size,
length, angle, rate or share, or a ratio (MEASURED: `12 ms`, `5.8-28.7x`, `197 MiB`, `0.3 m`,
`90 %`), or a column header naming a statistic (STATISTIC: p50, median, mean, a unit in brackets).
Not counted (NOT_MEASURED): code spans (flags, identifiers, literal inputs), a value right after a
flag (`--idle-timeout` (30 s)), version numbers, file:line references; counts and names (`16-beam`,
`2^64-1 points`, `exit 2`, `4x4`) carry no unit. The cells of the columns named after `settings:`
are inputs of what the table defines (a voxel size, a success threshold, a test's input) and may
carry units; their headers may not name a statistic.

usage: python3 scripts/figures.py list            each figure, its file, its sources, its command;
                                                  the reference tables; the tables that are neither
       python3 scripts/figures.py check [--strict] renders every figure and compares, scans every
                                                  reference table; exit 1 when a figure differs or
                                                  a reference table quotes a measured figure (with
                                                  --strict also when a table is neither)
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
REFERENCE = re.compile(r"^ *<!-- table: reference(?:; settings: (.+?))? -->\s*$")

# A number, a range or a bound (~, <=) followed by a unit of time, size, length, angle, rate or
# share; or a ratio such as 5.8x or 25-29x.
_NUM = (r"(?<![\w.^])(?:[~<>]=?\s*)?\d[\d,]*(?:\.\d+)?(?:e[+-]?\d+)?"
        r"(?:\s*(?:-|–|\.\.|to)\s*\d[\d,]*(?:\.\d+)?)?")
_UNIT = (r"\s?(?:[mµun]?s|sec|seconds?|min|minutes?|h|hours?|days?|%|[kKMGT]i?B|[mck]?m|m²|deg|°"
         r"|Hz|fps|(?:requests|calls|req)/s)(?:/s)?(?![\w²]|/[A-Za-z])")
MEASURED = re.compile(_NUM + _UNIT + r"|(?<![\w.])\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)?[x×](?!\w)")
STATISTIC = re.compile(r"\b(?:p\d\d|median|mean|average|std|throughput|latency"
                       r"|requests/s|calls/s)\b|\[(?:[mµu]?s|min|%|[kKMG]i?B|[mc]?m|deg)\]", re.I)
NOT_MEASURED = [re.compile(r"`?--[a-z][\w-]*`?\s*(?:\(|=|\s)\s*" + _NUM + _UNIT),  # a flag's value
                re.compile(r"`[^`]*`"),                                             # code spans
                re.compile(r"\bv?\d+\.\d+\.\d+\b"),                                 # versions
                re.compile(r"[\w./-]+\.\w+:\d+")]                                   # file:line

# Files written whole by a script: path -> the command that prints the same text.
GENERATED = {
    "docs/eval/crossview/tables.md":
        "python3 scripts/crossview_table.py docs/eval/crossview --with docs/eval/crossview-presets "
        "--with docs/eval/crossview-peer --stdout",
    "docs/eval/crossview-grid/tables.md":
        "python3 scripts/crossview_table.py docs/eval/crossview-grid --stdout",
}
for _d in ["outdoor", "indoor", "autzen", "issue8-outdoor", "issue8-indoor", "issue8-autzen"]:
    GENERATED[f"docs/eval/{_d}/tables.md"] = \
        f"python3 scripts/plot_eval.py docs/eval/{_d}/results.json --tables-only"


def markdown_files():
    """README.md, server/README.md and every Markdown file under docs/, relative to the root."""
    files = ["README.md", "server/README.md"]
    files += sorted(os.path.relpath(p, ROOT)
                    for p in glob.glob(os.path.join(ROOT, "docs", "**", "*.md"), recursive=True))
    return [f for f in files if os.path.exists(os.path.join(ROOT, f))]


def blocks(path):
    """The file's lines and its figures as (name, command, begin, end, unindented body, indent)."""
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
    """Line indexes where a Markdown table starts outside every span (begin, end) and code fence."""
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


def cells(row):
    """The stripped cells of a Markdown table row (escaped pipes and pipes in code kept)."""
    parts, cur, code = [], "", False
    row = row.strip()
    row = row[1:] if row.startswith("|") else row
    row = row[:-1] if row.endswith("|") and not row.endswith("\\|") else row
    for k, c in enumerate(row):
        if c == "`":
            code = not code
        if c == "|" and not code and (k == 0 or row[k - 1] != "\\"):
            parts.append(cur.strip())
            cur = ""
        else:
            cur += c
    return parts + [cur.strip()]


def measured_figures(text):
    """The measured figures quoted in a table cell (after removing what does not count)."""
    for pattern in NOT_MEASURED:
        text = pattern.sub(" ", text)
    return [m.group(0).strip() for m in MEASURED.finditer(text)]


def reference_problems(lines, start, settings):
    """What makes the reference table starting at line `start` quote a measurement, as strings."""
    rows = []
    i = start
    while i < len(lines) and lines[i].lstrip().startswith("|"):
        rows.append((i, cells(lines[i])))
        i += 1
    header = rows[0][1] if rows else []
    unknown = [c for c in settings if c not in header]
    problems = [f"settings column {c!r} is not in the header" for c in unknown]
    problems += [f"line {start + 1}: header {h!r} names a statistic" for h in header
                 if STATISTIC.search(h)]
    for i, row in rows[2:]:
        for col, cell in enumerate(row):
            if col < len(header) and header[col] in settings:
                continue
            problems += [f"line {i + 1}: {f!r} in {cell[:60]!r}" for f in measured_figures(cell)]
    return problems


def main(argv):
    """Lists, checks or updates every table (see the module's docstring); returns the exit code."""
    mode = argv[1] if len(argv) > 1 else "list"
    strict = "--strict" in argv[2:]
    if mode not in ("list", "check", "update"):
        print(__doc__, file=sys.stderr)
        return 2
    failures = 0
    rendered = 0
    unrendered = []
    references = []  # (path, line index, settings columns, problems)
    for path in markdown_files():
        lines, figs = blocks(path)
        spans = [(f[2], f[3]) for f in figs]
        if path in GENERATED:
            figs_here = [(os.path.basename(os.path.dirname(path)) + "/tables.md",
                          GENERATED[path], -1, len(lines), lines, "")]
        else:
            figs_here = figs
            for s in table_starts_outside(lines, spans):
                m = REFERENCE.match(lines[s - 1]) if s > 0 else None
                if not m:
                    unrendered.append((path, s + 1))
                    continue
                settings = [c.strip() for c in m.group(1).split(",")] if m.group(1) else []
                references.append((path, s, settings, reference_problems(lines, s, settings)))
            tables = set(table_starts_outside(lines, []))
            for i, line in enumerate(lines):
                if REFERENCE.match(line) and i + 1 not in tables:
                    print(f"FAIL {path}:{i + 1}: a reference marker with no table right after it")
                    failures += 1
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
    bad = [r for r in references if r[3]]
    if mode == "list":
        print(f"\nreference tables ({len(references)}; no measurement, `check` fails on a measured "
              "figure in one):")
        for path, s, settings, problems in references:
            print(f"  {path}:{s + 1}" + (f"  (settings: {', '.join(settings)})" if settings else "")
                  + (f"  QUOTES {len(problems)} MEASURED FIGURES" if problems else ""))
    elif mode == "check":
        for path, s, _, problems in references:
            print(f"{'FAIL' if problems else 'ok  '} reference table {path}:{s + 1}")
            for p in problems:
                print(f"       {p}")
        failures += len(bad)
    if mode == "list":
        tail = ":"
    else:
        tail = (" (" + ("--strict: each fails; " if strict else "") +
                "`figures.sh list` names them)") if unrendered else ""
    print(f"\nfigures: {rendered} rendered, {failures} differing or failing; {len(references)} "
          f"reference tables ({len(bad)} quoting a measured figure); {len(unrendered)} Markdown "
          "tables neither rendered from committed results nor reference" + tail)
    if mode == "list":
        for path, line in unrendered:
            print(f"  {path}:{line}")
    if mode == "check" and strict:
        failures += len(unrendered)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
