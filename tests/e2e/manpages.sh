#!/usr/bin/env bash
# manpages.sh: the manual pages in man/ render without a warning and say what
# the programs do.
#  1. Each page renders with man-db's own lint, as Debian runs it
#     (`man --warnings -E UTF-8 -l`): any line on stderr fails, and so does a
#     page without NAME, SYNOPSIS, DESCRIPTION, or whose .TH section is not its
#     file's.
#  2. Every command and option that `handeye --help` (and each
#     `handeye COMMAND --help`), `handeyectl --help` and `handeyed --help`
#     print appears in the matching page, and so does every method name
#     `handeye solve --help` lists; each handeye command has its own
#     subsection.
#  3. handeyed.conf(5) documents every key of daemon/config.c's table, and
#     only those, each once, in its section, with the default of the shipped
#     daemon/handeyed.conf (which tests/test_config.c holds equal to the
#     built-in defaults) and, for a number, the range of the table.
#  4. `make install-man` puts each page under share/man/man{1,5,8} of
#     DESTDIR/PREFIX, with its /usr/local/ paths rewritten for PREFIX, where
#     man finds it.
set -u
cd "$(dirname "$0")/../.." || exit 2
B=${B:-build}
BIN=$B/bin
fail=0
bad() { echo "manpages: $*"; fail=1; }

command -v man >/dev/null || { echo "manpages: man (man-db) is not installed (make deps)"; exit 1; }
pages=(man/handeyed.8 man/handeyectl.1 man/handeye.1 man/handeyed.conf.5)
TMP=$(mktemp -d); trap 'rm -rf "$TMP"' EXIT

# 1. lint and render; the rendered text (no hyphenation: the pages say .nh)
#    is what the checks below read, at a width where nothing wraps mid-token
for p in "${pages[@]}"; do
	[ -f "$p" ] || { bad "$p: missing"; continue; }
	name=$(basename "$p")
	LC_ALL=C.UTF-8 MANROFFSEQ='' MANWIDTH=80 man --warnings -E UTF-8 -l "$p" \
		>"$TMP/$name.txt" 2>"$TMP/$name.err"
	rc=$?
	[ $rc -eq 0 ] || bad "$p: man exited with status $rc"
	if [ -s "$TMP/$name.err" ]; then
		bad "$p: warnings:"; sed 's/^/    /' "$TMP/$name.err"
	fi
	for s in NAME SYNOPSIS DESCRIPTION; do
		grep -q "^$s\$" "$TMP/$name.txt" || bad "$p: no $s section"
	done
	sec=$(sed -n 's/^\.TH [^ ]* \([0-9]\).*/\1/p' "$p" | head -n 1)
	[ "$sec" = "${p##*.}" ] || bad "$p: .TH section '$sec' is not the file's (${p##*.})"
	LC_ALL=C.UTF-8 MANROFFSEQ='' MANWIDTH=400 man -E UTF-8 -l "$p" 2>/dev/null >"$TMP/$name.wide"
done

# 2. every command and option of the --help texts is in its page
# options: "--word-word" and single-letter "-x" tokens of a usage text
opts() { grep -oE '(^|[^A-Za-z0-9-])--?[A-Za-z][A-Za-z0-9-]*' | sed -E 's/^[^-]*//' | sort -u; }
has_word() { grep -qE -- "(^|[^A-Za-z0-9_-])$(sed 's/[.[\*^$]/\\&/g' <<<"$2")([^A-Za-z0-9_-]|\$)" "$1"; }
check_help() { # PAGE_TEXT WHAT: stdin is the help text
	local text=$1 what=$2 o
	for o in $(opts); do
		has_word "$text" "$o" || bad "$what: option $o is not in the page"
	done
}
for prog in handeye handeyectl handeyed; do
	[ -x "$BIN/$prog" ] || { bad "$BIN/$prog: not built (make all)"; }
done
if [ -x "$BIN/handeyed" ]; then
	"$BIN/handeyed" --help >"$TMP/handeyed.help" || bad "handeyed --help: exit status $?"
	check_help "$TMP/handeyed.8.wide" "handeyed --help" <"$TMP/handeyed.help"
	has_word "$TMP/handeyed.8.wide" "--help" || bad "handeyed(8): --help is not in the page"
fi
if [ -x "$BIN/handeyectl" ]; then
	"$BIN/handeyectl" --help >"$TMP/handeyectl.help" || bad "handeyectl --help: exit status $?"
	check_help "$TMP/handeyectl.1.wide" "handeyectl --help" <"$TMP/handeyectl.help"
	for c in $(sed -nE 's/^  ([a-z]+)( .*)?$/\1/p' "$TMP/handeyectl.help"); do
		grep -qE "^ {7}$c\$|^ {7}$c " "$TMP/handeyectl.1.wide" ||
			bad "handeyectl(1): command $c has no entry under COMMANDS"
	done
	[ -n "$(sed -nE 's/^  ([a-z]+)( .*)?$/\1/p' "$TMP/handeyectl.help")" ] ||
		bad "handeyectl --help lists no command"
fi
if [ -x "$BIN/handeye" ]; then
	"$BIN/handeye" --help >"$TMP/handeye.help" || bad "handeye --help: exit status $?"
	cmds=$(sed -nE 's/^  ([a-z][a-z-]*) .*/\1/p' "$TMP/handeye.help")
	[ -n "$cmds" ] || bad "handeye --help lists no command"
	for c in $cmds; do
		# its own subsection: "   NAME" alone on a line (.SS)
		grep -qE "^ {3}$c\$" "$TMP/handeye.1.wide" || bad "handeye(1): no subsection for '$c'"
		grep -qE "^handeye $c( |\$)" "$TMP/handeye.1.wide" ||
			grep -qE "^ +handeye $c( |\$)" "$TMP/handeye.1.wide" ||
			bad "handeye(1): '$c' is not in the SYNOPSIS"
		"$BIN/handeye" "$c" --help >"$TMP/$c.help" 2>&1 || bad "handeye $c --help: exit status $?"
		# its options within its own subsection (up to the next heading)
		awk -v c="$c" '/^   [a-z]/ { on = ($0 == "   " c) } /^[A-Z]/ { on = 0 } on' \
			"$TMP/handeye.1.wide" >"$TMP/handeye.1.$c"
		check_help "$TMP/handeye.1.$c" "handeye $c --help (subsection $c of handeye(1))" <"$TMP/$c.help"
	done
	for m in $(sed -n 's/^methods://p' "$TMP/solve.help" 2>/dev/null); do
		has_word "$TMP/handeye.1.wide" "$m" || bad "handeye(1): method $m is not in the page"
	done
	[ -n "$(sed -n 's/^methods://p' "$TMP/solve.help" 2>/dev/null)" ] ||
		bad "handeye solve --help lists no method"
fi

# 3. handeyed.conf(5) against daemon/config.c and the shipped handeyed.conf
/usr/bin/python3 - daemon/config.c daemon/handeyed.conf man/handeyed.conf.5 <<'PY' || fail=1
import re, sys

config_c, conf, page = sys.argv[1:4]
errors = []
src = open(config_c).read()

# the table: KS/KD/KI/KU(sec, key, field[, lo, hi]) and {"sec", "key", CFG_X, ...}
defines = {m.group(1): m.group(2) for m in re.finditer(r'#define\s+(CFG_\w+)\s+([-0-9.e]+)', src)}
def num(tok):
    tok = tok.strip()
    tok = defines.get(tok, tok)
    return float(tok)
table = re.search(r'cfg_keys\[\]\s*=\s*\{(.*?)\n\};', src, re.S).group(1)
keys = {}
for m in re.finditer(r'\bK([SDIU])\(\s*"(\w+)",\s*"(\w+)",\s*\w+(?:,\s*([^,()]+),\s*([^,()]+))?\)', table):
    kind, sec, key, lo, hi = m.groups()
    keys[(sec, key)] = (kind, (num(lo), num(hi)) if kind in "DI" else None)
for m in re.finditer(r'\{\s*"(\w+)",\s*"(\w+)",\s*(CFG_\w+)', table):
    keys[(m.group(1), m.group(2))] = (m.group(3), None)
if len(keys) < 30:
    errors.append("%s: only %d keys parsed from cfg_keys[]" % (config_c, len(keys)))

# the shipped file
shipped, sec = {}, None
for n, line in enumerate(open(conf), 1):
    s = line.strip()
    if not s or s[0] in ";#":
        continue
    m = re.match(r'\[(\w+)\]$', s)
    if m:
        sec = m.group(1)
        continue
    k, _, v = s.partition("=")
    shipped[(sec, k.strip())] = (v.strip(), n)

# the page: ".SS [sec]", then ".TP" + ".B key", its paragraph up to the next .TP/.SS/.SH
def plain(t):
    t = re.sub(r'\\f[BIRP]', '', t)
    t = t.replace('\\-', '-').replace('\\&', '').replace('\\(de', '°')
    return t.strip()
doc, sec, cur = {}, None, None
lines = open(page).read().split("\n")
section = None
for i, line in enumerate(lines):
    if line.startswith(".SH"):
        section = line[3:].strip().strip('"')
        cur = None
        continue
    if section != "KEYS":
        continue
    m = re.match(r'\.SS \[(\w+)\]$', line)
    if m:
        sec, cur = m.group(1), None
        continue
    if line.startswith(".TP") or line.startswith(".SS"):
        cur = None
        m = re.match(r'\.B (\w+)$', lines[i + 1]) if i + 1 < len(lines) else None
        if line.startswith(".TP") and m:
            cur = (sec, m.group(1))
            if cur in doc:
                errors.append("%s: [%s] %s documented twice" % (page, cur[0], cur[1]))
            doc[cur] = {"line": i + 2, "text": []}
        continue
    if cur:
        doc[cur]["text"].append(line)

def page_default(entry):
    t = entry["text"]
    for j, l in enumerate(t):
        if l.startswith("Default:"):
            rest = plain(l[len("Default:"):])
            if rest:
                return rest.rstrip(".")
            if j + 1 < len(t):
                m = re.match(r'\.BR? (\S+)(?: \.)?$', t[j + 1])
                if m:
                    return plain(m.group(1))
            return None
    return None

def page_range(entry):
    for l in entry["text"]:
        m = re.match(r'Range: (\S+) to (\S+?)\.?$', plain(l))
        if m:
            return float(m.group(1)), float(m.group(2))
    return None

def same(a, b):
    if a == b:
        return True
    try:
        return float(a) == float(b)
    except ValueError:
        return False

for k in sorted(set(keys) | set(shipped) | set(doc)):
    name = "[%s] %s" % k
    if k not in keys:
        errors.append("%s: %s is not a key of %s" % (page if k in doc else conf, name, config_c))
        continue
    if k not in shipped:
        errors.append("%s: %s is missing" % (conf, name))
    if k not in doc:
        errors.append("%s: %s is not documented" % (page, name))
        continue
    d = page_default(doc[k])
    if d is None:
        errors.append("%s:%d: %s has no 'Default:'" % (page, doc[k]["line"], name))
    elif k in shipped:
        want = shipped[k][0]
        got = "" if d == "empty" else d
        if not same(got, want):
            errors.append("%s:%d: %s: the page's default '%s' is not %s:%d's '%s'" % (
                page, doc[k]["line"], name, d, conf, shipped[k][1], want))
    kind, rng = keys[k]
    pr = page_range(doc[k])
    if rng is not None:
        if pr is None:
            errors.append("%s:%d: %s has no 'Range:' (%g to %g in %s)" % (
                page, doc[k]["line"], name, rng[0], rng[1], config_c))
        elif pr != rng:
            errors.append("%s:%d: %s: the page's range %g to %g is not %s's %g to %g" % (
                page, doc[k]["line"], name, pr[0], pr[1], config_c, rng[0], rng[1]))
    elif pr is not None:
        errors.append("%s:%d: %s has a 'Range:' but is not a number" % (page, doc[k]["line"], name))

for e in errors:
    print("manpages: " + e)
print("manpages: %d keys in %s, %d in %s, %d documented in %s" % (
    len(keys), config_c, len(shipped), conf, len(doc), page))
sys.exit(1 if errors else 0)
PY

# 4. make install puts them where man finds them, paths rewritten for PREFIX
if make -s install-man DESTDIR="$TMP/stage" PREFIX=/usr B="$B" >"$TMP/install.log" 2>&1; then
	for p in "${pages[@]}"; do
		n=$(basename "$p"); s=${n##*.}
		f=$TMP/stage/usr/share/man/man$s/$n
		[ -f "$f" ] || { bad "make install-man: no $f"; continue; }
		grep -q '/usr/local/' "$f" && bad "make install-man: $n still names /usr/local/ with PREFIX=/usr"
		t=${n%.*}
		MANPATH= man -M "$TMP/stage/usr/share/man" -w "$s" "$t" >/dev/null 2>&1 ||
			bad "man -M STAGE $s $t does not find the installed page"
	done
else
	bad "make install-man failed:"; sed 's/^/    /' "$TMP/install.log"
fi

[ $fail -eq 0 ] && echo "manpages: ${#pages[@]} pages render without warnings and cover the --help texts and every configuration key"
exit $fail
