"""``workbench report``: index.html references every plot, table and file of a result, and
every link resolves inside the folder (no network needed to view it)."""

from __future__ import annotations

import json
import re
import shutil
import urllib.parse
from html.parser import HTMLParser
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.report import anchor_of, unit_of
from workbench.report import write as report


class Page(HTMLParser):
    """The ids, links and table cells of a page."""

    def __init__(self, text: str):
        super().__init__()
        self.ids: set[str] = set()
        self.links: list[str] = []
        self.images: list[str] = []
        self.tables: dict[str, list[list[str]]] = {}
        self._table: str | None = None
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.images.append(a["src"])
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])
        if tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def sections(summary: dict, prefix: str = "") -> list[str]:
    """The dotted path of every table the summary holds (dicts and lists of dicts)."""
    out = []
    for key, value in summary.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and value:
            out += [path, *sections(value, path)]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            out.append(path)
    return out


def check_page(folder: Path) -> tuple[Page, dict]:
    page = Page((folder / "index.html").read_text())
    summary = json.loads((folder / "summary.json").read_text())
    for link in page.links:
        assert "://" not in link and not link.startswith("/") and ".." not in link, link
        assert (folder / link).is_file(), f"{link} does not resolve"
    files = [f for f in summary["files"] if f != "index.html"]
    assert sorted(f for f in files if f.endswith(".png")) == sorted(page.images)  # every plot, shown
    assert {f for f in files if not f.endswith(".png")} <= set(page.links)  # every file, linked
    for path in sections({k: v for k, v in summary.items() if k != "files"}):
        assert anchor_of("summary-" + path) in page.ids, f"the summary's {path} has no table"
    return page, summary


@pytest.mark.parametrize("name", ["impedance-plane", "manipulability", "dls-singularity"])
def test_the_page_shows_every_plot_table_and_file_of_the_result(name, shipped, tmp_path, capsys):
    out = tmp_path / name  # a copy: the shipped result is shared by every test
    shutil.copytree(shipped(name, plots=True)[0], out)
    assert main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out / 'index.html'}"
    page, summary = check_page(out)
    assert (out / "problem.toml").read_text() == Path(summary["problem"]["file"]).read_text()
    assert "problem" in page.ids
    text = (out / "index.html").read_text()  # a page to send: no folder of this machine on it
    assert str(out) not in text and str(Path(summary["problem"]["file"]).parent) not in text
    assert Path(summary["problem"]["file"]).name in text


def test_the_side_by_side_table_has_a_column_per_run_with_its_numbers(shipped, tmp_path):
    """dls-singularity compares J^-1 with damped least squares: the IK section's table shows
    both runs, each number the summary's to 4 digits, in metres where the key says _m."""
    solved, summary = shipped("dls-singularity", plots=True)
    out = tmp_path / "dls-singularity"  # a copy: the shipped result is shared by every test
    shutil.copytree(solved, out)
    assert main(["report", str(out)]) == 0
    page, _ = check_page(out)
    rows = page.tables[anchor_of("summary-ik.compare")]
    head = rows[0]
    runs = [summary["ik"], *summary["ik"]["compare"].values()]
    assert head[:2] == ["quantity", "unit"] and len(head) == 2 + len(runs)
    row = next(r for r in rows if r[0] == "max_position_error")
    assert row[1] == "m"
    assert [float(x) for x in row[2:]] == [pytest.approx(r["max_position_error_m"], rel=5e-4) for r in runs]


@pytest.mark.e2e
def test_a_compare_result_gets_the_comparison_table_of_compare_json(tmp_path):
    from tests.helpers import PROBLEMS
    from workbench.solve import solve

    # the plan at 250 Hz (7.5k steps a run, not 30k): the page's tables do not depend on the number of steps
    text = (PROBLEMS / "ct-joint.toml").read_text()
    text = text.replace('from = "stairway.toml"', f'from = "{PROBLEMS / "stairway.toml"}"\nrate = 250.0')
    (tmp_path / "p.toml").write_text(text + "\n[output]\nreport = true\nrate = 50\n")
    summary = solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None, compare=True)
    out = tmp_path / "out"
    assert {"index.html", "problem.toml", "compare.json"} <= set(summary["files"])
    assert sorted(p.name for p in out.iterdir()) == summary["files"]
    page, _ = check_page(out)
    runs = json.loads((out / "compare.json").read_text())
    table = page.tables["compare"]
    assert table[0][2:] == list(runs)
    first = runs[next(iter(runs))]["max_abs_tau"]  # a row per joint, named, in its unit
    rows = {r[0]: r for r in table}
    assert rows["max_abs_tau · d3"][1:3] == ["N", f"{first[2]:.4g}"]
    assert rows["max_abs_tau · theta1"][1:3] == ["N m", f"{first[0]:.4g}"]


def test_units_come_from_the_key_suffixes():
    assert unit_of("max_normal_force_N") == ("max_normal_force", "N")
    assert unit_of("cruise_speed_m_per_s") == ("cruise_speed", "m/s")
    assert unit_of("sigma_acceleration_per_s2") == ("sigma_acceleration", "1/s^2")
    assert unit_of("max_joint_error_last_s") == ("max_joint_error_last_s", "")  # over the last second
    assert unit_of("duration") == ("duration", "s") and unit_of("w") == ("w", "")


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda p: None, "not a result folder (no summary.json)"),
        (lambda p: p.mkdir(), "not a result folder (no summary.json)"),
        (lambda p: (p.mkdir(), (p / "summary.json").write_text("[1, 2")), "not a workbench summary"),
        (lambda p: (p.mkdir(), (p / "summary.json").write_text('{"robot": {}}')), "not a workbench summary"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(make, expected, tmp_path, capsys):
    folder = tmp_path / "r"
    make(folder)
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]
    assert not (folder / "index.html").exists()


def synthetic(folder: Path) -> dict:
    """A result folder written by hand: each kind of value the page lays out."""
    folder.mkdir()
    summary = {
        "problem": {"name": "demo", "description": "a <b>bold</b> claim", "file": "demo.toml"},
        "robot": {"name": "scara", "n": 4},
        "plan": {
            "duration": 2.0,
            "rate_hz": 1000.0,
            "elbow": "up",
            "task": ["x", "y"],
            "peak": [1.23456, 2.0],
            "long": list(range(12)),
            "matrix": [[1.0, 0.0], [0.0, 2.0]],
            "ok": True,
            "none": None,
            "mixed": ["a", 1],
            "segments": [
                {"index": 1, "length_m": 0.5, "kind": "line"},
                {"index": 2, "length_m": 0.25, "kind": "circle"},
            ],
            "limits": {"dq_max": [3.0, 4.0]},
        },
        "control": {
            "label": "a",
            "max_position_error_m": 0.00123456,
            "max_joint_error_last_s": 1e-7,
            "compare": {"b": {"label": "b", "max_position_error_m": 0.5, "gains": {"K": 1.0}}},
        },
        "files": ["summary.json", "x.png", "sim.csv", "gone.png"],
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "x.png").write_bytes(b"\x89PNG")
    (folder / "sim.csv").write_text("t\n0\n")
    return summary


def rows_of(page: Page, path: str) -> dict[str, list[str]]:
    return {row[0]: row[1:] for row in page.tables[anchor_of("summary-" + path)][1:]}


def test_the_values_of_a_summary_are_laid_out_with_their_units(tmp_path):
    folder = tmp_path / "r"
    synthetic(folder)
    assert main(["report", str(folder)]) == 0
    text = (folder / "index.html").read_text()
    page = Page(text)
    plan = rows_of(page, "plan")
    assert plan["duration"] == ["2", "s"] and plan["rate"] == ["1000", "Hz"] and plan["elbow"] == ["up", ""]
    assert plan["task"][0] == "x, y" and plan["peak"][0] == "[1.235, 2]" and plan["ok"][0] == "true"
    assert plan["long"][0] == "12 values from 0 to 11" and plan["matrix"][0] == "[1, 0; 0, 2]"
    assert plan["none"][0] == "null"
    assert plan["mixed"][0] == '["a", 1]'
    segments = page.tables[anchor_of("summary-plan.segments")]
    assert segments[0] == ["index", "length [m]", "kind"] and segments[2] == ["2", "0.25", "circle"]
    assert rows_of(page, "plan.limits")["dq_max"] == ["[3, 4]", ""]
    control = rows_of(page, "control")
    assert control["max_position_error"] == ["0.001235", "m"] and control["max_joint_error_last_s"] == ["1e-07", ""]
    side = page.tables[anchor_of("summary-control.compare")]  # the main run first, then the compared one
    assert side[0] == ["quantity", "unit", "a", "b"]
    assert {r[0]: r[1:] for r in side[1:]}["max_position_error"] == ["m", "0.001235", "0.5"]
    assert anchor_of("summary-control.compare.b.gains") in page.ids
    assert "a <b>bold</b> claim" not in text and "a &lt;b&gt;bold&lt;/b&gt; claim" in text  # escaped
    assert page.images == ["x.png"] and "sim.csv" in page.links and "gone.png" not in page.links
    assert "listed in summary.json but not in the folder: gone.png</p>" in text
    assert sorted(p.name for p in folder.iterdir()) == ["index.html", "sim.csv", "summary.json", "x.png"]


def test_the_page_is_written_with_the_users_permissions_and_replaces_the_old_one(tmp_path):
    import os

    folder = tmp_path / "r"
    synthetic(folder)
    (folder / "index.html").write_text("old")
    old = os.umask(0o027)
    try:
        main(["report", str(folder)])
    finally:
        os.umask(old)
    assert (folder / "index.html").read_text().startswith("<!doctype html>")
    assert (folder / "index.html").stat().st_mode & 0o777 == 0o640


def test_an_animation_is_shown_and_a_comparison_file_gets_its_table(tmp_path):
    folder = tmp_path / "r"
    summary = synthetic(folder)
    (folder / "animation.gif").write_bytes(b"GIF89a")
    runs = {
        "one": {"label": "one", "step_us": 10.0, "law": "pd"},
        "two": {"label": "two", "step_us": 20.0, "law": "pd"},
    }
    (folder / "compare.json").write_text(json.dumps(runs))
    summary["files"] += ["compare.json"]
    (folder / "summary.json").write_text(json.dumps(summary))
    main(["report", str(folder)])
    page = Page((folder / "index.html").read_text())
    assert "animation.gif" in page.links and "animation" in page.ids
    table = page.tables["compare"]
    assert table[0] == ["quantity", "unit", "one", "two"]
    body = {r[0]: r[1:] for r in table[1:]}
    assert body == {"step": ["us", "10", "20"]}  # the label is the column; a text the runs share is left out


def test_boundaries_headings_labels_and_anchors(tmp_path):
    """Ten numbers are shown whole and eleven by their range; eight rows of a matrix whole;
    numbers right-aligned; sections h3 under a stage and h4 below; the main run named by its
    label or its method; runs side by side only when there are two or more."""
    from workbench.report import render

    folder = tmp_path / "r"
    summary = synthetic(folder)
    summary["plan"] |= {"ten": list(range(10)), "eleven": list(range(11)), "rows8": [[1]] * 8, "rows9": [[1]] * 9}
    summary["plan"]["limits"]["deeper"] = {"a_m": 1.0}
    summary["ik"] = {"method": "first_order/inverse", "step_us": 5.0, "compare": {"dls": {"step_us": 6.0}}}
    summary["potentials"] = {"runs": {"J^-1": {"U": 1.0}, "DLS": {"U": 2.0}}, "alone": {"runs": {"only": {"U": 3.0}}}}
    del summary["files"]
    del summary["problem"]["name"]
    (folder / "summary.json").write_text(json.dumps(summary))
    text = render(folder)
    page = Page(text)
    plan = rows_of(page, "plan")
    assert plan["ten"][0] == "[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]" and plan["eleven"][0] == "11 values from 0 to 10"
    assert plan["rows8"][0] == "[" + "; ".join(["1"] * 8) + "]" and plan["rows9"][0].startswith("[[1], [1]")
    assert '<td class="num">2</td>' in text and "<td>up</td>" in text
    assert "<h3>plan.segments</h3>" in text and "<h4>plan.limits.deeper</h4>" in text
    assert rows_of(page, "plan.limits.deeper")["a"] == ["1", "m"]
    side = page.tables[anchor_of("summary-ik.compare")]
    assert side[0] == ["quantity", "unit", "first_order/inverse", "dls"] and side[1] == ["step", "us", "5", "6"]
    runs = page.tables[anchor_of("summary-potentials.runs")]
    assert runs[0][2:] == ["J^-1", "DLS"] and anchor_of("summary-potentials.runs.J^-1") in page.ids
    assert anchor_of("summary-potentials.alone.runs.only") in page.ids
    assert anchor_of("summary-potentials.alone.runs") in page.ids and "potentials.alone.runs: side by side" not in text
    assert "<h1>r</h1>" in text  # no name recorded: the folder's
    assert anchor_of("summary-a.B/c d^-1") == "summary-a-B-c-d--1"  # "^" becomes "-"; "-" is kept


def test_an_mp4_is_shown_as_a_video(tmp_path):
    folder = tmp_path / "r"
    synthetic(folder)
    (folder / "animation.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    main(["report", str(folder)])
    assert '<video id="animation" src="animation.mp4" controls></video>' in (folder / "index.html").read_text()


def test_the_page_lists_itself_nowhere_and_an_unlisted_animation_once(tmp_path):
    folder = tmp_path / "r"
    summary = synthetic(folder)
    summary["files"] += ["index.html", "animation.gif"]
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "animation.gif").write_bytes(b"GIF89a")
    main(["report", str(folder)])
    main(["report", str(folder)])  # again, over its own page
    text = (folder / "index.html").read_text()
    page = Page(text)
    assert "index.html" not in page.links and "index.html" not in text.split("not in the folder:")[-1]
    assert page.links.count("animation.gif") == 1
    assert "<h1>demo</h1>" in text and "robot <b>scara</b> (4 joints)" in text


def test_a_page_that_cannot_be_written_is_one_line_and_leaves_no_temporary(tmp_path, capsys):
    import os

    folder = tmp_path / "r"
    synthetic(folder)
    (folder / "index.html").mkdir()  # a folder in the page's place: the rename fails
    (folder / "index.html" / "keep").write_text("")
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "index.html: could not write the report (" in err[0]
    assert sorted(p.name for p in folder.iterdir()) == ["index.html", "sim.csv", "summary.json", "x.png"]
    (folder / "index.html" / "keep").unlink()
    (folder / "index.html").rmdir()
    old = os.umask(0)
    try:
        main(["report", str(folder)])
    finally:
        os.umask(old)
    assert (folder / "index.html").stat().st_mode & 0o777 == 0o666


def test_every_part_of_the_page_is_where_it_belongs(tmp_path):
    """The headings, the problem file, numbers right-aligned in every kind of table, empty
    and one-item lists, missing record fields, the main run unnamed, texts that differ
    between runs, short lists side by side, a broken compare.json, and no table of files."""
    from workbench.report import render

    folder = tmp_path / "r"
    summary = synthetic(folder)
    summary = {"files": summary.pop("files") + ["problem.toml", "animation.gif", "compare.json"], **summary}
    summary["plan"] |= {"empty": [], "one": [{"a_m": 1.5}]}
    summary["plan"]["segments"][1]["radius_m"] = 0.1
    summary["identify"] = {"rank": 3, "compare": {"x": {"rank": 4, "law": "w", "tau": [1.0] * 10, "t11": [1.0] * 11}}}
    summary["identify"] |= {"law": "v", "tau": [2.0] * 10, "t11": [2.0] * 11, "empty": [], "single": [5.0]}
    summary["identify"]["compare"]["x"] |= {"empty": [], "single": [6.0]}
    summary["note"] = "a top-level text"
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "problem.toml").write_text('[problem]\nname = "<demo>"\n')
    (folder / "animation.gif").write_bytes(b"GIF89a")
    (folder / "compare.json").write_text("{not json")
    text = render(folder)
    page = Page(text)
    for heading in ("Animation", "Plots", "Summary", "Problem file", "Files", "plan", "note"):
        assert f"<h2>{heading}</h2>" in text
    assert "<h2>Comparison</h2>" not in text and "compare" not in page.tables  # compare.json unreadable
    assert '<img id="animation" src="animation.gif"' in text
    assert "<pre id='problem'>[problem]\nname = &quot;&lt;demo&gt;&quot;\n</pre>" in text
    assert "<h1>demo</h1><p>a &lt;b&gt;bold&lt;/b&gt; claim</p>" in text
    assert '<th>duration</th><td class="num">2</td><td>s</td>' in text and "<th>elbow</th><td>up</td>" in text
    segments = page.tables[anchor_of("summary-plan.segments")]
    assert segments[0][-1] == "radius [m]" and segments[1][-1] == "" and segments[2][-1] == "0.1"
    assert '<td class="num">0.25</td><td>circle</td>' in text
    assert rows_of(page, "plan")["empty"] == ["[]", ""] and anchor_of("summary-plan.one") in page.ids
    side = {r[0]: r[1:] for r in page.tables[anchor_of("summary-identify.compare")][1:]}
    assert page.tables[anchor_of("summary-identify.compare")][0][2:] == ["identify (main)", "x"]
    assert side["law"] == ["", "v", "w"] and side["rank"] == ["", "3", "4"]
    assert side["tau"] == ["", "[2, 2, 2, 2, 2, 2, 2, 2, 2, 2]", "[1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    assert "t11" not in side and "empty" not in side  # eleven numbers and an empty list are no cells
    assert side["single"] == ["", "[5]", "[6]"]
    assert '<th>rank</th><td></td><td class="num">3</td><td class="num">4</td>' in text
    assert rows_of(page, "note") == {"note": ["a top-level text", ""]}
    assert anchor_of("summary-files") not in page.ids and page.links.count("x.png") == 2  # the image and its link
    assert unit_of("_m") == ("_m", "")


def test_a_received_result_cannot_inject_markup_or_link_files_outside(tmp_path):
    """summary.json written by someone else: robot.n and file names with quotes and tags
    are escaped, and only plain files of the folder itself are linked or shown."""
    folder = tmp_path / "r"
    folder.mkdir()
    evil = 'x" onerror="alert(1)'
    (folder / f"{evil}.png").write_bytes(b"")
    (folder / "ok.csv").write_text("t\n0\n")
    (tmp_path / "outside.csv").write_text("t\n0\n")
    (folder / "link.csv").symlink_to(tmp_path / "outside.csv")
    summary = {
        "problem": {"name": "<script>alert(1)</script>"},
        "robot": {"name": "r", "n": "<script>alert(2)</script>"},
        "files": ["/etc/passwd", "../outside.csv", "link.csv", f"{evil}.png", "ok.csv", "javascript:alert(3)"],
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    page = report(folder).read_text()
    assert "<script>" not in page and 'onerror="' not in page
    assert "/etc/passwd" not in page.split("<h2>Summary</h2>")[0]  # listed in the summary table only, never linked
    hrefs = re.findall(r'(?:href|src)="([^"]*)"', page)
    png = urllib.parse.quote(f"{evil}.png", safe="")
    assert sorted(hrefs) == sorted([png, png, "ok.csv"]), hrefs  # a plot is its image and its link to enlarge it


def test_the_problems_own_result_comes_first_and_plots_say_what_they_show(shipped, tmp_path):
    """A control problem's page: the control table before the plan's, the control plots
    before the plan's, each plot captioned by what it shows and linked to its full size."""
    out = tmp_path / "ct"
    shutil.copytree(shipped("impedance-plane", plots=True)[0], out)
    text = report(out).read_text()
    assert text.index("<h2>control</h2>") < text.index("<h2>plan</h2>") < text.index("<h2>timings_s</h2>")
    assert text.index('src="control_force.png"') < text.index('src="path_3d.png"')
    assert "<figcaption>Contact: the normal force on the end effector (control_force.png)</figcaption>" in text
    assert '<a href="control_force.png"><img src="control_force.png"' in text


def test_a_single_file_page_carries_its_plots_and_links_to_nothing(shipped, tmp_path, capsys):
    """--single-file: report.html whose every image is a data URL holding the PNG's own bytes,
    no link to the folder's files (they are listed), index.html left as it was."""
    import base64

    out = tmp_path / "ct"
    shutil.copytree(shipped("impedance-plane", plots=True)[0], out)
    assert main(["report", str(out), "--single-file"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out / 'report.html'}"
    assert not (out / "index.html").exists()
    text = (out / "report.html").read_text()
    images = re.findall(r'<img src="data:image/png;base64,([^"]+)" alt="[^"]*\(([^)"]+\.png)\)"', text)
    assert sorted(name for _, name in images) == sorted(p.name for p in out.glob("*.png")) and len(images) >= 4
    for data, name in images:
        assert base64.b64decode(data) == (out / name).read_bytes()
    assert "href=" not in text and "<li>sim.csv</li>" in text


def test_a_single_file_page_inlines_an_animation_with_its_own_media_type(tmp_path):
    """A GIF is inlined as image/gif and an MP4 as video/mp4, each its file's bytes."""
    import base64

    from PIL import Image

    from workbench.report import _inline

    Image.new("RGB", (8, 8), "red").save(tmp_path / "animation.gif")
    (tmp_path / "animation.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    for name, kind in (("animation.gif", "image/gif"), ("animation.mp4", "video/mp4"), ("ANIM.GIF", "image/gif")):
        if name == "ANIM.GIF":
            (tmp_path / name).write_bytes((tmp_path / "animation.gif").read_bytes())
        url = _inline(tmp_path, name)
        head, data = url.split(",", 1)
        assert head == f"data:{kind};base64" and base64.b64decode(data) == (tmp_path / name).read_bytes()


def test_captions_say_what_a_plot_shows_and_fall_back_to_its_name():
    from workbench.report import caption

    assert caption("control_torques.png") == "Closed loop: the applied torques, with the limits (control_torques.png)"
    assert caption("sweep-heatmap-control.chattering.png") == (
        "Sweep: heatmap control.chattering (sweep-heatmap-control.chattering.png)"
    )
    assert caption("sweep-pareto.png") == "Sweep: pareto (sweep-pareto.png)"
    assert caption("mine.png") == "mine.png"  # a file no stage writes: its name


def test_joint_vectors_parameters_estimates_and_timings_are_tables_with_names_and_units(tmp_path):
    """A vector of one value a joint is a row per joint, named and in the joint's unit (the
    SCARA's d3 in N, m/s); pi is a table a parameter (plant, model, estimate, the unit by its
    name); an identification's estimates are the rows ``workbench identify`` prints; the
    numbers of timings_s are in s."""
    from workbench.identification.table import identification_rows

    folder = tmp_path / "r"
    folder.mkdir()
    robot = {"name": "scara", "n": 4, "joint_names": ["theta1", "theta2", "d3", "theta4"]}
    robot["joint_kinds"] = ["revolute", "revolute", "prismatic", "revolute"]
    identify = {
        "rank": 2, "cond": 12.5, "base_parameters": ["m_l4", "I_m2"], "true_base": [5.0, 1e-4],
        "std_method": "bootstrap (3 draws)", "pi_names": ["m_l4", "I_m2"], "plant_pi": [5.0, 1e-4],
        "model_pi": [1.0, 1e-4],
        "methods": {"wls": {"beta": [4.99, 1.1e-4], "rel_std_percent": [0.5, 3.0], "pi_hat": [4.99, 1.1e-4]}},
    }  # fmt: skip
    summary = {
        "problem": {"name": "demo"},
        "robot": robot,
        "control": {
            "max_abs_tau": [4.0, 3.5, 88.7, 0.02],
            "dq_max": [3.0, 4.0, 1.0, 6.0],
            "pi_names": ["m_l4", "m_l4*l4", "I_m2"],
            "plant_pi": [5.0, -0.03, 1e-4],
            "model_pi": [1.0, -0.03, 1e-4],
            "pi_hat_final": {"m_l4": 4.9, "m_l4*l4": -0.03, "I_m2": 1e-4},
        },
        "identify": identify,
        "timings_s": {"control": 0.5, "total": 1.25},
        "files": ["summary.json"],
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(folder)]) == 0
    page = Page((folder / "index.html").read_text())
    control = rows_of(page, "control")
    assert control["max_abs_tau · d3"] == ["88.7", "N"] and control["max_abs_tau · theta1"] == ["4", "N m"]
    assert control["dq_max · d3"] == ["1", "m/s"] and "max_abs_tau" not in control and "plant_pi" not in control
    pi = page.tables[anchor_of("summary-control.pi_hat_final")]
    assert pi[0] == ["parameter", "unit", "plant", "model", "estimate"]
    assert pi[1] == ["m_l4", "kg", "5", "1", "4.9"] and pi[2][:2] == ["m_l4*l4", "kg m"] and pi[3][1] == "kg m^2"
    estimates = page.tables[anchor_of("summary-identify-estimates")]
    assert [tuple(r) for r in estimates] == identification_rows(identify)
    assert estimates[1] == ["m_l4", "5", "4.99 (0.5)"]
    wls = page.tables[anchor_of("summary-identify.methods.wls-parameters")]
    assert wls[1] == ["m_l4", "kg", "5", "1", "4.99"]
    assert rows_of(page, "timings_s") == {"control": ["0.5", "s"], "total": ["1.25", "s"]}
    summary["control"]["compare"] = {"b": {"max_abs_tau": [1.0, 2.0, 30.0, 0.5]}}  # side by side: a row per joint
    (folder / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(folder)]) == 0
    side = Page((folder / "index.html").read_text()).tables[anchor_of("summary-control.compare")]
    assert ["max_abs_tau · d3", "N", "88.7", "30"] in side
