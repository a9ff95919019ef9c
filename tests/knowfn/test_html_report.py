"""knowfn.html_report: the page's content and escaping, and the page in a real headless
Chromium (no console or page errors, the table and the plots there, a non-blank screenshot).

The browser test needs Debian's ``chromium`` (``/usr/bin/chromium``, or ``KNOWFN_CHROMIUM``)
and the ``playwright`` package (the ``report`` extra); ``make test`` installs both. Without
them it fails, saying how to install them: it never skips. ``KNOWFN_HTML_SCREENSHOT=FILE.png``
keeps a copy of its screenshot.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from knowfn.errors import KnowfnError
from knowfn.html_report import cell, render_html, svg_plot, text, write_html
from knowfn.report import AccuracyReport
from knowfn.runs import MetricsWriter, RunFolder

EVIL = "<script>alert(1)</script>\x1b[31mred"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def _rows() -> list[dict[str, Any]]:
    return [
        {"name": "follow_ball", "kind": "guide", "coverage": 0.75, "followed": 120,
         "policy_agreement": 0.61, "advantage": 0.0123, "weight": 1.25, "prior": 1.0,
         "evidence": 400},
        {"name": EVIL, "kind": "guide", "coverage": 0.1, "followed": 3, "weight": 0.5,
         "prior": 1.0, "evidence": 40, "policy_agreement": None},
        {"name": "no_left_at_wall", "kind": "constrain", "coverage": 0.2, "blocked": 7},
        {"name": "ball_x", "kind": "feature", "coverage": 0.9, "undefined": 10, "faults": 0},
    ]


def make_run(path: Path, *, weights: bool = True, episodes: int = 30, seed: int = 7
             ) -> RunFolder:
    """A run folder as agents/run.py writes one (run.json, config.json, report.json,
    metrics.jsonl), built by hand so these tests need no torch."""
    folder = RunFolder(path)
    path.mkdir(parents=True)
    folder.write_info({"env": "CartPole-v1", "label": f"cartpole {EVIL}", "seed": seed,
                       "total_steps": 3000, "steps_done": 3000, "status": "finished",
                       "tutor": True, "rules_file": "cartpole.yaml",
                       "rules_sha256": "ab" * 32})
    folder.write_text("config.json", json.dumps({"total_steps": 3000, "lr": 1e-3}))
    AccuracyReport.from_records(_rows(), {"advised": 3000, "actions": ["l", "r"]}).save(
        folder.file("report.json"))
    writer = MetricsWriter(folder)
    rng = np.random.default_rng(0)
    for e in range(1, episodes + 1):
        step = 100 * e
        writer.write({"type": "episode", "step": step, "episode": e,
                      "return": float(20 + 5 * e + rng.normal()), "length": 100,
                      "tutor_share": 0.5})
        rec: dict[str, Any] = {"type": "train", "step": step, "episodes": e, "updates": e,
                               "loss": None}
        if weights:
            rec["weights"] = {"follow_ball": 1 + e / 40, EVIL: 1 - e / 80}
        writer.write(rec)
    writer.close()
    return folder


# --- content ------------------------------------------------------------------------------
def test_user_strings_are_escaped_everywhere(tmp_path: Path) -> None:
    page = render_html(make_run(tmp_path / "r").path)
    assert "<script" not in page  # the rule name, the label, the legend: all text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "\x1b" not in page and "\\x1b[31mred" in page
    assert text('a"b&<') == "a&quot;b&amp;&lt;"


def test_the_page_has_facts_rule_table_features_and_both_plots(tmp_path: Path) -> None:
    page = render_html(make_run(tmp_path / "r").path)
    for fact in ("CartPole-v1", "cartpole.yaml", "ab" * 32, "3000"):
        assert fact in page
    rules, features = page.index("<h2>Rules (3)</h2>"), page.index("<h2>Features (1)</h2>")
    assert rules < features and page.index("follow_ball") < features
    assert page.index("ball_x<") > features  # the feature row is in its own table only
    assert page.count("<svg") == 2
    assert page.count("<title>follow_ball</title>") == 1  # one unbroken weight line
    assert "<title>episode return</title>" in page and "mean of last 20" in page
    # no network: no script, no external URL, a CSP that forbids loading anything
    assert "default-src 'none'" in page
    assert not re.search(r"(src|href)=|https?://(?!www\.w3\.org/2000/svg)", page)


def test_cells_render_dicts_compactly_and_none_as_empty() -> None:
    assert cell(None) == ""
    assert cell({"LEFT": 0.5, "FIRE": 0.25}) == "LEFT: 0.5, FIRE: 0.25"
    assert cell(0.123456) == "0.1235" and cell(float("nan")) == "nan"
    assert cell([1, 2]) == "1, 2" and cell(True) == "true"


def test_columns_the_report_adds_later_are_rendered(tmp_path: Path) -> None:
    from knowfn.html_report import _table

    html = _table([{"name": "r", "kind": "guide", "polarity": {"LEFT": 0.75},
                    "agreement_lo": 0.2, "trust": None}])
    assert "<th>polarity</th>" in html and "LEFT: 0.75" in html
    assert "agreement_<wbr>lo" in html and "trust" not in html  # an all-empty column is left out


def test_a_run_without_weights_says_so_and_still_plots_returns(tmp_path: Path) -> None:
    page = render_html(make_run(tmp_path / "r", weights=False).path)
    assert "no weights in metrics.jsonl" in page and page.count("<svg") == 1


def test_a_folder_without_a_report_is_a_one_line_error(tmp_path: Path) -> None:
    folder = make_run(tmp_path / "r")
    folder.file("report.json").unlink()
    with pytest.raises(KnowfnError) as info:
        write_html(folder.path)
    assert "report.json" in str(info.value) and "\n" not in str(info.value)
    assert not folder.file("report.html").exists()
    with pytest.raises(KnowfnError, match="not a run folder"):
        write_html(tmp_path)


def test_nulls_break_a_line_and_an_empty_plot_is_a_note() -> None:
    svg = svg_plot([("w", [(0, 1.0), (1, 2.0), (2, None), (3, 1.0), (4, 0.5)])],
                   title="t", xlabel="x", ylabel="y")
    assert svg.count("<polyline") == 2
    assert "nothing to plot" in svg_plot([("w", [(0, None)])], title="t", xlabel="x",
                                         ylabel="y")


# --- a real headless browser --------------------------------------------------------------
def _browser() -> tuple[Any, str]:
    """playwright's sync API and the Chromium binary, or a failure that says how to get them
    (CI installs both: a missing browser must not pass as a skip)."""
    exe = os.environ.get("KNOWFN_CHROMIUM", "/usr/bin/chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the HTML report's browser test needs playwright: pip install -e "
                    "'.[report]' (make test does it); never `playwright install`, the "
                    "system chromium is used")
    if shutil.which(exe) is None:
        pytest.fail(f"the HTML report's browser test needs headless Chromium at {exe}: "
                    f"apt-get install -y chromium (make test does it), or set "
                    f"KNOWFN_CHROMIUM to the binary")
    return sync_playwright, exe


def test_the_report_opens_in_headless_chromium_cleanly(tmp_path: Path) -> None:
    sync_playwright, exe = _browser()
    page_file = write_html(make_run(tmp_path / "r").path)
    start = time.monotonic()
    errors: list[str] = []
    requests: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}")
                    if m.type in ("error", "warning") else None)
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(page_file.as_uri(), wait_until="load")
            assert page.title().startswith("knowfn report: cartpole <script>")
            assert page.locator("table").count() >= 3  # facts, rules, features
            header = page.locator("table").nth(1).locator("th").all_inner_texts()
            assert header[:2] == ["name", "kind"] and "weight" in header
            names = page.locator("table").nth(1).locator("tbody tr td:first-child")
            assert names.all_inner_texts() == ["follow_ball", EVIL.replace("\x1b", "\\x1b"),
                                               "no_left_at_wall"]
            assert page.locator("script").count() == 0
            assert page.locator("svg").count() == 2
            assert page.locator("svg").first.locator("polyline.series").count() == 2
            box = page.locator("svg").first.bounding_box()
            assert box is not None and box["width"] > 300 and box["height"] > 150
            png = page.screenshot(full_page=True)
        finally:
            browser.close()
    assert errors == []
    assert [u for u in requests if not u.startswith("file://")] == []
    _check_not_blank(png)
    keep = os.environ.get("KNOWFN_HTML_SCREENSHOT")
    if keep:
        Path(keep).write_bytes(png)
    assert time.monotonic() - start < 60  # ~7 s idle, ~13 s on a busy machine: a hang guard


def _check_not_blank(png: bytes) -> None:
    """The screenshot decodes, is page-sized, and is not one colour: text and lines drew."""
    from PIL import Image  # matplotlib's dependency, so always installed

    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    assert img.shape[0] >= 600 and img.shape[1] >= 1000, img.shape
    dark = (img < 128).mean()
    assert 0.002 < dark < 0.5, f"{dark:.4f} of the pixels are dark: blank or garbled page"
    assert img.std() > 5


# --- knowfn compare --weights ----------------------------------------------------------------
def test_compare_plots_weights_and_tolerates_runs_without(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    from knowfn.cli import main
    from knowfn.commands.compare import WeightLog, mean_weights

    with_w = make_run(tmp_path / "a")
    without = make_run(tmp_path / "b", weights=False, seed=8)  # (one group: each seed once)
    png = tmp_path / "w.png"
    assert main(["compare", str(with_w.path), str(without.path), "--weights", str(png)]) == 0
    out = capsys.readouterr().out
    assert f"weights: {png}" in out and f"no weights logged: {without.path}" in out
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert img.std() > 5  # lines and a legend, not an empty canvas
    # nothing logged any weights: a note, no file, and the table still prints
    png.unlink()
    assert main(["compare", str(without.path), "--weights", str(png)]) == 0
    out = capsys.readouterr().out
    assert "none of the runs logged guide weights" in out and "label" in out
    assert not png.exists()
    # the mean over runs, per guide and step; a run missing a point leaves it out
    logs: list[WeightLog] = [[(100, {"g": 1.0}), (200, {"g": 2.0})],
                             [(100, {"g": 3.0, "h": None})]]
    assert mean_weights(logs) == {"g": [(100, 2.0), (200, 2.0)]}


def test_a_damaged_weights_field_names_the_file_and_line(tmp_path: Path) -> None:
    folder = make_run(tmp_path / "r", episodes=2)
    with folder.file("metrics.jsonl").open("a") as f:
        f.write(json.dumps({"type": "train", "step": 300, "weights": {"g": "high"}}) + "\n")
    with pytest.raises(KnowfnError, match=r"metrics\.jsonl:5: field 'weights' weight of 'g' "
                                          r"must be a number or null"):
        folder.metrics()


def test_non_finite_weights_are_written_as_null(tmp_path: Path) -> None:
    folder = make_run(tmp_path / "r", episodes=1)
    writer = MetricsWriter(folder)
    writer.write({"type": "train", "step": 200, "weights": {"g": float("nan"), "h": 2.0}})
    writer.close()
    assert "NaN" not in folder.file("metrics.jsonl").read_text()
    assert folder.metrics("train")[-1]["weights"] == {"g": None, "h": 2.0}


def test_a_folder_where_report_html_goes_is_one_line(tmp_path: Path) -> None:
    from knowfn.runs import RunError

    folder = make_run(tmp_path / "r")
    (folder.path / "report.html").mkdir()
    with pytest.raises(RunError, match=r"report.html is not a regular file .*move it away"):
        write_html(folder.path)
