#!/usr/bin/env bash
# docs.sh: the README stays a user's README and its links hold.
#  - README.md has at most 400 lines, and its first code block holds the two
#    commands `make deps && make demo` and `make test`, whose targets exist;
#  - every relative link of README.md and docs/*.md names a file that exists
#    and, with a #fragment, a heading of that file (GitHub's anchors);
#  - every docs/*.md is linked from the README ("Where the rest is");
#  - every reason string of the quality gate, the solver, SfM and the daemon
#    (the literals of solver/gate.cc, daemon/hed_calib.c, ...) has a row in
#    the README's troubleshooting table;
#  - the docs cite build/bench/RESULTS.md, the file `make bench` writes
#    (tests/bench/run.sh), for the current numbers.
set -u
cd "$(dirname "$0")/../.." || exit 2
/usr/bin/python3 - <<'PY'
import os, re, subprocess, sys

errors = []
readme = open("README.md", encoding="utf-8").read()
n = readme.count("\n")
if n > 400:
    errors.append("README.md has %d lines (at most 400)" % n)

block = re.search(r"```sh\n(.*?)```", readme, re.S)
cmds = [l.split("#")[0].strip() for l in block.group(1).splitlines()] if block else []
if cmds[:2] != ["make deps && make demo", "make test"]:
    errors.append("README.md: the first code block is not the two commands: %r" % cmds[:2])
env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
targets = subprocess.run(["make", "-pnq", "-f", "Makefile"], capture_output=True, text=True,
                         env=env).stdout
for t in ("deps", "demo", "test", "bench", "install"):
    if not re.search(r"^%s:" % t, targets, re.M):
        errors.append("make has no target '%s'" % t)

def slug(h):
    h = re.sub(r"[^\w\- ]", "", h.strip().lower())
    return h.replace(" ", "-")

files = ["README.md"] + sorted("docs/" + f for f in os.listdir("docs") if f.endswith(".md"))
heads = {}
for f in files:
    text = re.sub(r"```.*?```", "", open(f, encoding="utf-8").read(), flags=re.S)
    heads[f] = {slug(m.group(1)) for m in re.finditer(r"^#+ (.*)$", text, re.M)}
linked = set()
for f in files:
    text = open(f, encoding="utf-8").read()
    for m in re.finditer(r"\]\(([^)\s]+)\)", text):
        link = m.group(1)
        if re.match(r"[a-z]+:", link):
            continue
        path, _, frag = link.partition("#")
        target = os.path.normpath(os.path.join(os.path.dirname(f), path)) if path else f
        if f == "README.md":
            linked.add(target)
        if not os.path.exists(target):
            errors.append("%s: link %s: no such file" % (f, link))
        elif frag and target.endswith(".md") and frag not in heads.get(target, set()):
            errors.append("%s: link %s: no heading with that anchor" % (f, link))
for f in files[1:]:
    if f not in linked:
        errors.append("%s is not linked from README.md" % f)
for f in ("README.md", "docs/measurements.md"):
    if "build/bench/RESULTS.md" not in open(f, encoding="utf-8").read():
        errors.append("%s does not cite build/bench/RESULTS.md" % f)
if "RESULTS.md" not in open("tests/bench/run.sh").read():
    errors.append("tests/bench/run.sh does not write RESULTS.md")

# every reason a calibration or a refusal can carry has its row in the README's
# troubleshooting table (the row quotes the reason's first words)
def literals_after(src, pat):
    out = []
    for m in re.finditer(pat, src):
        i, parts = m.end(), []
        while True:
            mm = re.match(r'\s*"((?:[^"\\]|\\.)*)"', src[i:])
            if not mm:
                break
            parts.append(mm.group(1))
            i += mm.end()
        if parts:
            out.append("".join(parts))
    return out
def reason_key(fmt):
    for seg in re.split(r"%[-+ #0-9.]*[a-zA-Z]", fmt):
        seg = re.split(r"[:(]", seg)[0].strip()
        if len(seg) >= 8:
            return seg[:30]
    return None
reason_sources = {
    "solver/gate.cc": r'reject\(r,|const char \*fmt =|\?(?=\s*")|:(?=\s*")',
    "solver/api.cc": r'fail_result\(r, name,|r->reason, sizeof\(r->reason\),',
    "solver/timeoffset.cc": r"r\.why =",
    "solver/sfm/recon.cc": r"\bwhy =",
    "solver/sfm/sfm_api.cc": r"r->reason, sizeof\(r->reason\),",
    "daemon/hed_calib.c": r"snprintf\(reason, len,",
    "daemon/state.c": r"snprintf\(reason, (?:reason_)?len,",
    "daemon/work.c": r"snprintf\(why, sizeof\(why\),|work_fail\(o,",
}
n_reasons = 0
for f, pat in reason_sources.items():
    if not os.path.exists(f):
        errors.append("%s: missing (the reason sources moved?)" % f)
        continue
    for lit in literals_after(open(f).read(), pat):
        k = reason_key(lit)
        if k is None:
            continue
        n_reasons += 1
        if k not in readme:
            errors.append("README.md: no troubleshooting row for %s's reason '%s...'" % (f, lit[:60]))
if n_reasons < 25:
    errors.append("only %d reasons found in the sources (the patterns no longer match?)" % n_reasons)

for e in errors:
    print("docs: " + e)
print("docs: README.md has %d lines; the links of %d files and %d reasons checked" % (n, len(files), n_reasons))
sys.exit(1 if errors else 0)
PY
