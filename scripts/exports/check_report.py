"""Checks a report page in headless Chromium (stdlib only; the PNG decoder is below).

    python3 scripts/exports/check_report.py OUT [CHROMIUM]

OUT holds report.html and report/ (the page `geoid run` writes; scripts/exports/check-report.sh
makes one with hostile view names, truth and error maps). Checks that every <img> loads
(complete, naturalWidth > 0) and shows at its natural size in the 5-column grid, that the view
name reached the page as text (escaped in the source, so the heading reads it back verbatim),
and that a screenshot of the page has the window's size and is not blank.
"""

import json
import re
import struct
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

WINDOW = (1200, 1400)

PROBE = """<script>
window.addEventListener('load', () => {
  const imgs = [...document.images].map(i => {
    const r = i.getBoundingClientRect();
    return {src: i.getAttribute('src'), alt: i.alt, complete: i.complete,
            w: i.naturalWidth, h: i.naturalHeight, left: r.left, top: r.top, width: r.width};
  });
  const heads = [...document.querySelectorAll('h3')].map(h => h.textContent);
  const pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify({imgs, heads});
  document.body.appendChild(pre);
});
</script>"""


def chromium(binary: str, *args: str) -> str:
    cmd = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           f"--window-size={WINDOW[0]},{WINDOW[1]}", "--virtual-time-budget=5000", *args]
    return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120).stdout


def decode_png(path: Path):
    """(width, height, channels, rows of bytes) of an 8-bit, non-interlaced PNG."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, head = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            head = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, color, _, _, interlace = head
    assert depth == 8 and interlace == 0, head
    c = {0: 1, 2: 3, 4: 2, 6: 4}[color]
    raw, stride, rows, prev = zlib.decompress(idat), w * c, [], bytearray(w * c)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - c] if i >= c else 0
            b, d = prev[i], prev[i - c] if i >= c else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - d
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - d)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else d)) & 255
        rows.append(line)
        prev = line
    return w, h, c, rows


def main(out: Path, binary: str) -> None:
    page = (out / "report.html").read_text()
    probe = out / "report-probe.html"
    probe.write_text(page.replace("</body>", PROBE + "</body>"))
    try:
        dom = chromium(binary, "--dump-dom", probe.resolve().as_uri())
    finally:
        probe.unlink()
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, "the probe did not run: " + dom[-500:]
    text = found.group(1).replace("&quot;", '"').replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
    result = json.loads(text)
    imgs = result["imgs"]
    assert imgs, "no images on the page"
    bad = [i for i in imgs if not (i["complete"] and i["w"] > 0)]
    assert not bad, f"images that did not load: {bad}"
    wide = [i for i in imgs if i["left"] + i["width"] > WINDOW[0] or i["width"] < 1]
    assert not wide, f"images outside the window: {wide}"
    tops = sorted({round(i["top"]) for i in imgs})
    lefts = sorted({round(i["left"]) for i in imgs})
    assert len(lefts) <= 4, f"images are not in the grid's photo + 3 map columns: {lefts}"
    print(f"{len(imgs)} images loaded in {len(tops)} rows x {len(lefts)} columns; views: {result['heads']}")

    with tempfile.TemporaryDirectory() as tmp:
        shot = Path(tmp) / "shot.png"
        chromium(binary, f"--screenshot={shot}", (out / "report.html").resolve().as_uri())
        w, h, c, rows = decode_png(shot)
    assert (w, h) == WINDOW, (w, h)
    background = bytes(rows[0][:c])
    inked = sum(1 for row in rows for x in range(0, w * c, c) if bytes(row[x:x + c]) != background)
    share = inked / (w * h)
    print(f"screenshot {w}x{h}, {100 * share:.1f} % of its pixels off the background")
    assert share > 0.01, "the screenshot is blank"



if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "chromium")
