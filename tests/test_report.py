"""The documentation: generated pages equal what their data give, and the site builds without a warning."""

import subprocess
import sys

import pytest

from lgpmarl.studies import report


def test_every_generated_page_is_what_make_report_writes():
    """A committed page that differs from its data (a hand-edited table, a stale result) fails here: run `make report`."""
    stale = {str(p.relative_to(report.ROOT)) for p, text in report.pages().items() if p.read_text() != text}
    assert stale == set()


def test_a_block_is_rendered_from_its_data_and_unknown_blocks_are_refused():
    page = "intro\n<!-- report:headline -->\n| stale |\n<!-- /report:headline -->\nafter\n"
    filled = report.fill(page)
    assert "| stale |" not in filled and filled.startswith("intro\n") and filled.endswith("after\n")
    assert "| algae, 3 vehicles |" in filled and report.fill(filled) == filled
    with pytest.raises(ValueError, match="unknown generated block"):
        report.fill("<!-- report:nothing -->\n<!-- /report:nothing -->")


def test_the_spread_of_one_policy_among_several_is_named_by_a_part_of_its_label():
    folder = "results/window_58x38/wqp_n3"  # two D-DQL policies beside the baselines
    table = report.spread_table(folder, "window_s0")
    assert "| wqp_paper_n3_mu_window_s0 minus |" in table
    assert "| D-DQL (wqp_paper_n3_mu_s0.pt) |" in table and "| LMPP |" in table
    with pytest.raises(ValueError, match="names 2 of the planners"):
        report.spread_table(folder, "D-DQL")


def test_the_config_reference_lists_every_key_with_its_range():
    page = report.config_page()
    for key in ("`benchmark.cell_m`", "`gp.spacing_m`", "`observation.window_m`", "`algo.lr`", "`episodes`"):
        assert key in page
    assert "| `agents` | int | `3` | an integer >= 1 |" in page


def test_the_documentation_site_builds_strict(tmp_path):
    """`make docs`: mkdocs (the `docs` extra, installed by `make install`) builds the site with no warning."""
    mkdocs = [sys.executable, "-m", "mkdocs"]
    run = subprocess.run([*mkdocs, "build", "--strict", "-d", str(tmp_path / "site")], cwd=report.ROOT,
                         capture_output=True, text=True, env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "WARNING" not in run.stderr
