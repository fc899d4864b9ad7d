#!/usr/bin/python3
"""Checks of the calibration report page for tests/e2e/report.sh.

  static PAGE               the page is self-contained: no script, no link, no
                            reference to anything outside it
  instrument PAGE OUT       OUT = PAGE + a script that measures every figure in
                            the browser and writes the numbers into the DOM
  check DOM PNG STATUS      the measured numbers (chromium --dump-dom of OUT)
                            show every figure rendered, and the screenshot PNG
                            is not blank
"""
import html
import json
import re
import sys

# The report's colours (report/svg.cc): tracker, camera.
C_TRACKER = "#1f5fa8"
C_CAMERA = "#e07b00"

# What each figure must draw on a calibration with an X (ok or rejected):
# (stroke colours that must appear with a non-empty box, fewest circles,
# fewest visible elements). The simulated sessions have 90 frames.
FIGURES = {
    "checks": ([], 0, 20),
    "paths": ([C_TRACKER, C_CAMERA], 2, 40),
    "residuals": ([], 60, 60),
    "offset": ([C_TRACKER, C_CAMERA], 1, 20),
    "axes": ([], 50, 40),
}

PROBE_JS = r"""
<script>
(function () {
  var figs = [];
  document.querySelectorAll('svg[data-figure]').forEach(function (s) {
    var r = s.getBoundingClientRect(), b = s.getBBox(), vis = 0, strokes = {};
    s.querySelectorAll('path,circle,rect,text').forEach(function (e) {
      var bb = e.getBBox();
      if (bb.width > 0 || bb.height > 0) {
        vis++;
        var c = e.getAttribute('stroke');
        if (c) { strokes[c] = (strokes[c] || 0) + 1; }
      }
    });
    figs.push({name: s.getAttribute('data-figure'), w: r.width, h: r.height,
               bw: b.width, bh: b.height, visible: vis, strokes: strokes,
               circles: s.querySelectorAll('circle').length});
  });
  var un = [];
  document.querySelectorAll('[data-unavailable]').forEach(function (e) {
    un.push(e.getAttribute('data-unavailable'));
  });
  var v = document.querySelector('[data-figure=verdict]');
  var reason = v && v.querySelector('.reason');
  var pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify({
    figures: figs, unavailable: un,
    verdict: v ? v.className : '', verdict_top: v ? v.getBoundingClientRect().top : -1,
    verdict_h: v ? v.getBoundingClientRect().height : 0,
    status_text: v ? v.querySelector('.status').textContent : '',
    reason: reason ? reason.textContent : ''});
  document.body.appendChild(pre);
})();
</script>
"""


def fail(msg):
    print("  report_probe: " + msg)
    return 1


def static(page):
    text = open(page, encoding="utf-8").read()
    bad = 0
    for pat, what in [(r"<script", "a script"), (r"<link", "a link element"),
                      (r"<img", "an image element"), (r"<iframe|<object|<embed", "an embed"),
                      (r"(?i)https?:|file:|//[a-z0-9.-]+\.[a-z]{2,}/", "a network or file reference"),
                      (r"\b(?:src|href)\s*=", "a src or href attribute"),
                      (r"url\((?!#)", "a url() that is not a fragment"),
                      (r"@import", "a CSS import")]:
        m = re.search(pat, text)
        if m:
            bad += fail("%s: %s at offset %d: %r" % (page, what, m.start(),
                                                     text[max(0, m.start() - 40):m.end() + 40]))
    if not text.lstrip().startswith("<!DOCTYPE html>"):
        bad += fail(page + ": not an HTML5 page")
    if "<svg" not in text:
        bad += fail(page + ": no inline SVG")
    return 1 if bad else 0


def instrument(page, out):
    text = open(page, encoding="utf-8").read()
    i = text.rindex("</body>")
    open(out, "w", encoding="utf-8").write(text[:i] + PROBE_JS + text[i:])
    return 0


def check_png(png):
    import cv2
    import numpy as np
    img = cv2.imread(png)
    if img is None:
        return fail(png + ": no readable screenshot")
    h, w = img.shape[:2]
    ink = np.mean(np.any(img < 200, axis=2))
    colours = len(np.unique(img.reshape(-1, 3)[::7], axis=0))
    print("  screenshot %dx%d: %.1f %% ink, %d colours" % (w, h, 100 * ink, colours))
    if ink < 0.02 or colours < 20:
        return fail(png + ": the screenshot is blank")
    # the verdict banner (green, amber or red) is in the first 200 rows
    top = img[:200].reshape(-1, 3).astype(int)
    sat = np.max(top, axis=1) - np.min(top, axis=1)
    if np.mean(sat > 80) < 0.05:
        return fail(png + ": no coloured verdict banner at the top")
    return 0


def check(dom, png, status):
    text = open(dom, encoding="utf-8").read()
    m = re.search(r'<pre id="probe">(.*?)</pre>', text, re.S)
    if not m:
        return fail(dom + ": the probe script did not run")
    d = json.loads(html.unescape(m.group(1)))
    bad = 0
    print("  verdict %r at y=%.0f, status %r, reason %r" %
          (d["verdict"], d["verdict_top"], d["status_text"], d["reason"]))
    if status not in d["verdict"].split() or d["verdict_h"] <= 0:
        bad += fail("the verdict does not show the status %r" % status)
    if d["verdict_top"] < 0 or d["verdict_top"] > 50:
        bad += fail("the verdict is not at the top of the page")
    if status != "ok" and len(d["reason"]) < 10:
        bad += fail("a %s result without its reason in the verdict" % status)
    if d["unavailable"]:
        bad += fail("figures not drawn: %s" % d["unavailable"])
    seen = {}
    for f in d["figures"]:
        seen[f["name"]] = f
        print("  figure %-9s %4.0fx%-4.0f content %4.0fx%-4.0f visible %4d circles %4d" %
              (f["name"], f["w"], f["h"], f["bw"], f["bh"], f["visible"], f["circles"]))
        if f["w"] <= 0 or f["h"] <= 0 or f["bw"] <= 0 or f["bh"] <= 0:
            bad += fail("figure %s has an empty box" % f["name"])
    for name, (colours, circles, visible) in FIGURES.items():
        f = seen.get(name)
        if not f:
            bad += fail("figure %s missing" % name)
            continue
        for c in colours:
            if f["strokes"].get(c, 0) < 1:
                bad += fail("figure %s draws nothing in %s" % (name, c))
        if f["circles"] < circles or f["visible"] < visible:
            bad += fail("figure %s: %d circles, %d visible elements (need %d, %d)" %
                        (name, f["circles"], f["visible"], circles, visible))
    bad += check_png(png)
    return 1 if bad else 0


def main(argv):
    if len(argv) >= 3 and argv[1] == "static":
        return static(argv[2])
    if len(argv) >= 4 and argv[1] == "instrument":
        return instrument(argv[2], argv[3])
    if len(argv) >= 5 and argv[1] == "check":
        return check(argv[2], argv[3], argv[4])
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
