"""``evo-design report DIR``: one self-contained HTML page (no server, no network) for a search
folder or a compare folder.

A search's page: the before -> after table (imitation metrics on the target clips and the test
split, and the plausibility figures of both bodies), the search curve and the bodies' picture
(``curve.png``, ``bodies.png``), a video of the base and the found body doing the clip side by
side as the frozen controller drives them, and an interactive 3D view of the exported character
(the skinned glTF with its simulated motion, shown by the bundled three.js viewer,
``evo_design.export.viewer``). A compare folder's page: the PPO vs CMA-ES tables and plot.
Pictures, video, model and viewer are all inlined (base64 and a script), so the one file can be
mailed or opened from disk.
"""
from __future__ import annotations

import base64
import html
import json
import math
import tempfile
from pathlib import Path

from bodies import Design, build_humanoid
from controller.checkpoint import Controller
from evo_design.export.character import ExportError, SearchFolder, export_character, find_clip
from evo_design.export.motion import simulate
from evo_design.export.viewer import viewer_bundle
from evo_design.report import BODY_ROWS, METRICS, plausibility, searched_out

VIDEO_SIZE = 360
"""Height and width (pixels) of each body's half of the side-by-side video."""

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #1d232b; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; } caption { text-align: left; color: #556; }
td, th { border-bottom: 1px solid #d5dae1; padding: 0.3em 0.8em; text-align: right; }
td:first-child, th:first-child { text-align: left; }
.better { color: #1b7f3b; } .worse { color: #b3261e; }
img, video { max-width: 100%; border: 1px solid #d5dae1; }
#viewer { width: 100%; height: 520px; display: block; border: 1px solid #d5dae1; }
.note { color: #556; font-size: 0.9em; }
"""

_LABELS = {"success_rate": "success rate", "mpjpe": "MPJPE (mm)", "mpjpe_g": "MPJPE-g (mm)",
           "accel": "acceleration error (mm/frame²)", "return": "imitation return"}
_LOWER_IS_BETTER = {"mpjpe", "mpjpe_g", "accel"}

_ERROR_HOOK = """<script>
// Errors and warnings the page's scripts raise, kept where a headless browser test reads them.
(function () {
  function keep(kind, args) {
    var text = Array.prototype.map.call(args, String).join(" ");
    var key = kind === "error" ? "consoleErrors" : "consoleWarnings";
    var seen = JSON.parse(document.documentElement.dataset[key] || "[]");
    seen.push(text);
    document.documentElement.dataset[key] = JSON.stringify(seen);
  }
  var error = console.error, warn = console.warn;
  console.error = function () { keep("error", arguments); error.apply(console, arguments); };
  console.warn = function () { keep("warning", arguments); warn.apply(console, arguments); };
  window.addEventListener("error", function (e) { keep("error", [e.message]); });
  window.addEventListener("unhandledrejection", function (e) { keep("error", [e.reason]); });
})();
</script>"""


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _img(path: Path, alt: str) -> str:
    if not path.is_file():
        return f'<p class="note">({html.escape(path.name)} is missing)</p>'
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{_b64(path.read_bytes())}">'


def _num(key: str, v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if key == "success_rate":
        return f"{100 * v:.1f}%"
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def _change(key: str, a, b) -> str:
    """The class of a found value against the base one: better, worse or none."""
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (a, b)) or a == b:
        return ""
    if key in _LOWER_IS_BETTER:
        return "better" if b < a else "worse"
    if key in ("success_rate", "return"):
        return "better" if b > a else "worse"
    return ""


def metrics_table(result: dict) -> str:
    """The imitation metrics, base -> found, on the targets and the test split."""
    rows = []
    for key in METRICS + ("return",):
        cells = [f"<td>{_LABELS[key]}</td>"]
        for part in ("target", "test_split"):
            a = result["base"][part].get(key)
            b = result["best"][part].get(key)
            cells.append(f"<td>{_num(key, a)}</td>"
                         f'<td class="{_change(key, a, b)}">{_num(key, b)}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    n_t, n_s = result["base"]["target"]["clips"], result["base"]["test_split"]["clips"]
    return ("<table><caption>the frozen controller on each body (success: the mean joint "
            "distance never passes the failure distance)</caption>"
            f"<tr><th></th><th>targets ({n_t}): base</th><th>found</th>"
            f"<th>test split ({n_s}): base</th><th>found</th></tr>" + "".join(rows) + "</table>")


def body_table(base: dict, found: dict) -> str:
    """The plausibility figures (``evo_design.report.plausibility``) of both bodies."""
    rows = []
    for key, label, form in BODY_ROWS:
        note = (f" <span class='note'>({html.escape(found['asymmetry_field'])})</span>"
                if key == "asymmetry" and found.get("asymmetry_field") else "")
        if key == "fields_moved":
            label = f"{label} (of {found['fields']})"
        rows.append(f"<tr><td>{html.escape(label)}</td><td>{form.format(base[key])}</td>"
                    f"<td>{form.format(found[key])}{note}</td></tr>")
    if "outside_preset" in found:
        cells = [("yes" if not b["outside_preset"] else
                  f"no <span class='note'>({html.escape(b['outside_preset'])})</span>")
                 for b in (base, found)]
        rows.append(f"<tr><td>in the {html.escape(found['preset'])} preset</td><td>{cells[0]}</td>"
                    f"<td>{cells[1]}</td></tr>")
    return ("<table><caption>the bodies</caption><tr><th></th><th>base</th><th>found</th></tr>"
            + "".join(rows) + "</table>")


def _document(title: str, body: str, *, viewer: str = "") -> str:
    return ("<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style>{_ERROR_HOOK}</head>"
            f"<body><h1>{html.escape(title)}</h1>{body}{viewer}</body></html>\n")


def search_page(folder: SearchFolder, *, clip: str, glb: bytes, video: bytes | None,
                bodies: tuple[dict, dict], resets: tuple[tuple[int, ...], tuple[int, ...]],
                viewer_js: str) -> str:
    """The page of a search folder (see the module docstring); ``bodies`` and ``resets``:
    the base's and the found body's plausibility figures and failure frames on ``clip``."""
    search = folder.result["search"]
    clips = ", ".join(search["clips"][:4]) + (" ..." if len(search["clips"]) > 4 else "")
    title = f"A body for {clips}"
    checks = folder.result.get("checks", {})
    warn = "".join(f"<p class='worse'>warning: {html.escape(w)}</p>"
                   for w in checks.get("warnings", []))

    def fate(r: tuple[int, ...]) -> str:
        return "gets through" if not r else f"falls behind at frame {r[0]} (put back {len(r)}x)"

    parts = [
        f"<p>{html.escape(search['method'].upper())} search, {search.get('evaluations', '?')} "
        f"designs, {search.get('steps', '?')} control steps, objective "
        f"{html.escape(str(search.get('objective', 'episode')))}: "
        f"{search['base_objective']:.2f} (base) -> {search['best_objective']:.2f} (found). "
        f"Checkpoint <code>{html.escape(Path(folder.checkpoint).name)}</code>.</p>",
        warn, "<h2>Before -> after</h2>", metrics_table(folder.result),
        body_table(*bodies), "<h2>Search</h2>", _img(folder.path / "curve.png", "search curve"),
        "<h2>The bodies</h2>", _img(folder.path / "bodies.png", "base and found body"),
        f"<h2>Doing {html.escape(clip)}: base (left) and found (right)</h2>",
        f"<p class='note'>Simulated in MuJoCo, driven by the frozen controller. Base body: "
        f"{fate(resets[0])}; found body: {fate(resets[1])}.</p>",
        (f'<video controls loop muted autoplay playsinline src="data:video/mp4;base64,'
         f'{_b64(video)}"></video>' if video else "<p class='note'>(no video: rendering "
                                                  "needs OpenGL)</p>"),
        f"<h2>The found character in 3D: {html.escape(clip)}</h2>",
        "<p class='note'>The skinned glTF of <code>evo-design export</code> with the simulated "
        "motion; drag to orbit, scroll to zoom.</p>",
    ]
    script = viewer_js.replace("</script", "<\\/script")  # cannot end its own element
    viewer = (f'<canvas id="viewer"></canvas><script type="text/plain" id="character-glb">'
              f"{_b64(glb)}</script><script>{script}</script>")
    return _document(title, "".join(parts), viewer=viewer)


def _markdown_tables(text: str) -> str:
    """The Markdown pipe tables and paragraphs of ``compare.md`` as HTML."""
    out, rows = [], []

    def flush() -> None:
        if rows:
            head, *body = rows
            out.append("<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head)
                       + "</tr>" + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>"
                                                            for c in r) + "</tr>" for r in body)
                       + "</table>")
            rows.clear()

    for line in text.splitlines():
        line = line.strip()
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):
                rows.append(cells)
            continue
        flush()
        if line.startswith("#"):
            out.append(f"<h2>{html.escape(line.lstrip('#').strip())}</h2>")
        elif line:
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "".join(out)


def compare_page(folder: Path) -> str:
    """The page of a compare folder: its tables (``compare.md``) and plot (``compare.png``)."""
    doc = json.loads((folder / "compare.json").read_text())
    md = folder / "compare.md"
    tables = _markdown_tables(md.read_text()) if md.is_file() else ""
    clips = ", ".join(doc.get("clips", [])[:4])
    return _document(f"PPO vs CMA-ES: {clips}", tables + "<h2>Best return so far</h2>"
                     + _img(folder / "compare.png", "PPO vs CMA-ES"))


def write_report(folder: str | Path, *, clip: str | None = None, library: str | None = None,
                 checkpoint: str | None = None) -> Path:
    """Write ``folder/report.html`` for a search or compare folder and return its path; a
    search's character is exported beside it (``character.glb``)."""
    from controller.motion.render import RenderError, save_pair

    folder = Path(folder)
    if (folder / "compare.json").is_file():
        page = compare_page(folder)
    else:
        sf = SearchFolder.load(folder)
        viewer_js = viewer_bundle().read_text(encoding="utf-8")
        controller = Controller.load(checkpoint or sf.checkpoint)
        name = clip or sf.clips[0]
        target = find_clip(name, controller, library_dir=library)
        base = Design.default()
        motions = [simulate(controller, target, d) for d in (base, sf.design)]
        exported = export_character(sf.design, target, controller, glb=folder / "character.glb",
                                    motion=motions[1])
        bodies = [build_humanoid(d) for d in (base, sf.design)]
        try:
            with tempfile.TemporaryDirectory() as tmp:
                path = save_pair(*[(h.model, m.qpos) for h, m in zip(bodies, motions)],
                                 target.fps, Path(tmp) / "pair.mp4", height=VIDEO_SIZE,
                                 width=VIDEO_SIZE)
                video = path.read_bytes()
        except RenderError:
            video = None
        search = sf.result.get("search", {})
        fixed = searched_out(search.get("fixed") or (), symmetric=bool(search.get("symmetric")))
        page = search_page(sf, clip=target.name, glb=exported.glb.read_bytes(), video=video,
                           bodies=tuple(plausibility(d, fixed=fixed) for d in (base, sf.design)),
                           resets=tuple(m.resets for m in motions), viewer_js=viewer_js)
    out = folder / "report.html"
    out.write_text(page, encoding="utf-8")
    return out


__all__ = ["ExportError", "compare_page", "search_page", "write_report"]
