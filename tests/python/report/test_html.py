"""The HTML report (issue 15): one self-contained page, checked in a real headless browser
(Debian's chromium-headless-shell, which `make test` installs from debian-deps.txt): the
screenshot is not blank and the tables and figures are in the DOM."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dse.report.html import write_html_page
from dse.viz.interactive import theta_along_drive

BROWSERS = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")


def _report(tmp_path: Path) -> Path:
    files = tmp_path / "report_files"
    files.mkdir()
    fig = Figure(figsize=(4, 3))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [1.6, 0.9, 0.7], color="tab:red", linewidth=4)
    fig.savefig(files / "curve.png", dpi=80)
    md = tmp_path / "report.md"
    md.write_text(
        "# dse report\n\nHeld-out cycles, moving:\n\n"
        "| method | d(ζ,π*) m | cycles |\n|---|---:|---:|\n"
        "| θ0 | 1.53 | 753 |\n| pidirl-set | 1.02 | 753 |\n\n"
        "![ED curves](report_files/curve.png)\n",
        encoding="utf-8",
    )
    return md


def test_the_page_embeds_every_figure_and_keeps_the_tables(tmp_path: Path) -> None:
    page = write_html_page(_report(tmp_path))
    assert page == tmp_path / "report.html"
    text = page.read_text(encoding="utf-8")
    assert "<table>" in text and "<td>pidirl-set</td>" in text
    assert 'src="data:image/png;base64,' in text
    assert "report_files/" not in text  # nothing points outside the page
    assert "<title>dse report</title>" in text


def test_a_figure_missing_from_disk_is_named(tmp_path: Path) -> None:
    md = _report(tmp_path)
    (tmp_path / "report_files" / "curve.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"report\.md: 1 figure\(s\) not found.*curve\.png"):
        write_html_page(md)


def _browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path is not None:
            return path
    pytest.skip(
        "no headless browser: apt-get install chromium-headless-shell (debian-deps.txt; "
        "`make test` installs it)"
    )


def _explore() -> dict[str, str]:
    """θ along a drive of two methods: the interactive figure under the static one."""
    t = np.arange(30) * 0.1
    arrays = {
        m: {"arrays": {"segment_id": np.zeros(30, dtype=np.int64), "time_s": t,
                       "theta_raw": np.exp(np.outer(np.sin(t + k), np.ones(15)))}}
        for k, m in enumerate(("piirl", "pidirl"))
    }  # fmt: skip
    names = [f"f{k}" for k in range(15)]
    return {"curve.png": theta_along_drive(arrays, ["piirl", "pidirl"], ("segment_id", 0), names,
                                           "log10 θ per cycle")}  # fmt: skip


def test_an_interactive_figure_goes_under_its_static_one(tmp_path: Path) -> None:
    page = write_html_page(_report(tmp_path), interactive=_explore()).read_text()
    assert page.count('class="plotly-graph-div"') == 1
    assert page.index("<img") < page.index("plotly-graph-div")
    assert "<script>" in page.split("</head>")[0]  # plotly.js inlined once, in the head
    with pytest.raises(ValueError, match=r"interactive figure\(s\) \['nothing.png'\]"):
        (tmp_path / "b").mkdir()
        write_html_page(_report(tmp_path / "b"), interactive={"nothing.png": "<div></div>"})


def test_the_page_renders_in_a_headless_browser(tmp_path: Path) -> None:
    browser = _browser()
    page = write_html_page(_report(tmp_path), interactive=_explore())
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]
    url = page.resolve().as_uri()
    shot = tmp_path / "shot.png"
    subprocess.run(
        [browser, *flags, f"--screenshot={shot}", "--window-size=1000,1400", url],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    pixels = mpimg.imread(shot)[..., :3]
    assert pixels.shape[0] >= 700 and pixels.shape[1] >= 900
    # Not blank: text, table rules and the red curve; the figure's red appears.
    assert float(pixels.std()) > 0.02
    red = (pixels[..., 0] > 0.7) & (pixels[..., 1] < 0.3) & (pixels[..., 2] < 0.3)
    assert int(red.sum()) > 50, "the embedded figure is not drawn"
    dom = subprocess.run(
        [browser, *flags, "--virtual-time-budget=10000", "--dump-dom", url],
        check=True, capture_output=True, text=True, timeout=120,
    ).stdout  # fmt: skip
    assert dom.count("<tr>") == 3 and "<td>pidirl-set</td>" in dom
    assert dom.count("<img") == 1
    # plotly.js ran: the figure is drawn as SVG, one line per feature of the method shown.
    assert 'class="main-svg"' in dom
    assert dom.count('class="js-line"') >= 15  # the shown method's 15 lines (and its legend)
