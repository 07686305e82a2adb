"""``workbench report``: index.html references every plot, table and file of a result, and
every link resolves inside the folder (no network needed to view it)."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.report import anchor_of, unit_of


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
    out, _ = shipped(name, plots=True)
    assert main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out / 'index.html'}"
    page, summary = check_page(out)
    assert (out / "problem.toml").read_text() == Path(summary["problem"]["file"]).read_text()
    assert "problem" in page.ids


def test_the_side_by_side_table_has_a_column_per_run_with_its_numbers(shipped):
    """dls-singularity compares J^-1 with damped least squares: the IK section's table shows
    both runs, each number the summary's to 4 digits, in metres where the key says _m."""
    out, summary = shipped("dls-singularity", plots=True)
    main(["report", str(out)])
    page, _ = check_page(out)
    rows = page.tables[anchor_of("summary-ik.compare")]
    head = rows[0]
    runs = [summary["ik"], *summary["ik"]["compare"].values()]
    assert head[:2] == ["quantity", "unit"] and len(head) == 2 + len(runs)
    row = next(r for r in rows if r[0] == "max_position_error")
    assert row[1] == "m"
    assert [float(x) for x in row[2:]] == [pytest.approx(r["max_position_error_m"], rel=5e-4) for r in runs]


def test_a_compare_result_gets_the_comparison_table_of_compare_json(tmp_path):
    from tests.helpers import PROBLEMS
    from workbench.solve import solve

    text = (PROBLEMS / "ct-joint.toml").read_text().replace('"stairway.toml"', f'"{PROBLEMS / "stairway.toml"}"')
    (tmp_path / "p.toml").write_text(text + "\n[output]\nreport = true\nrate = 50\n")
    summary = solve(tmp_path / "p.toml", tmp_path / "out", progress=lambda m: None, compare=True)
    out = tmp_path / "out"
    assert {"index.html", "problem.toml", "compare.json"} <= set(summary["files"])
    assert sorted(p.name for p in out.iterdir()) == summary["files"]
    page, _ = check_page(out)
    runs = json.loads((out / "compare.json").read_text())
    table = page.tables["compare"]
    assert table[0][2:] == list(runs)
    row = next(r for r in table if r[0] == "max_abs_tau")  # a list per run, shown whole
    assert row[2] == "[" + ", ".join(f"{v:.4g}" for v in runs[next(iter(runs))]["max_abs_tau"]) + "]"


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
