"""`highway-loop report` (training/evaluation/results_page.py): a page made from evaluate folders,
pooled, checked for their suite and score versions, and the same numbers as the folders."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from training import cli

RUN = ["--scenario", "light", "--scenario", "exit-deadline", "--split", "test", "--episodes", "2",
       "--env-config", "time_limit=6", "--jobs", "1", "--no-plots"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    a, b = base / "rules", base / "search"
    assert cli.main(["evaluate", *RUN, "--agents", "idm", "fsm", "--out", str(a)]) == 0
    assert cli.main(["evaluate", *RUN, "--agents", "mobil", "--out", str(b)]) == 0
    return a, b


def test_the_page_pools_the_folders_and_gives_their_scores(runs, tmp_path):
    a, b = runs
    page_file = tmp_path / "results.md"
    assert cli.main(["report", str(a), str(b), "--out", str(page_file)]) == 0
    page = page_file.read_text()
    assert (tmp_path / "results_scores.png").stat().st_size > 1000
    rows = [r for folder in runs for r in csv.DictReader((folder / "episodes.csv").open())]
    for agent in ("idm", "fsm", "mobil"):
        for scenario in ("light", "exit-deadline"):
            mean = np.mean([float(r["score"]) for r in rows if r["agent"] == agent and r["scenario"] == scenario])
            line = next(l for l in page.splitlines() if l.startswith(f"| {agent} |") and "IQM" not in l)
            assert f"{mean:.3f}" in line  # the score table's cell of the pooled episodes
    assert "## Task success" in page and re.search(r"\(\d/2\)", page)
    assert f"highway-loop report {a} {b}" in page and "--split test" in page


def test_the_page_regenerates_the_same(runs, tmp_path):
    first, second = tmp_path / "one.md", tmp_path / "two.md"
    cli.main(["report", *map(str, runs), "--out", str(first), "--no-plots"])
    cli.main(["report", *map(str, runs), "--out", str(second), "--no-plots"])
    assert first.read_text() == second.read_text()


def _refused(args, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(["report", *args])
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_a_folder_of_another_suite_version_is_refused_by_name(runs, tmp_path, capsys):
    old = tmp_path / "old"
    old.mkdir()
    summary = json.loads((runs[0] / "summary.json").read_text())
    summary["config"]["suite_version"] = -1
    (old / "summary.json").write_text(json.dumps(summary))
    (old / "episodes.csv").write_text((runs[0] / "episodes.csv").read_text())
    err = _refused([str(old), "--out", str(tmp_path / "x.md")], capsys)
    assert "suite version -1" in err and str(old) in err and not (tmp_path / "x.md").exists()


def test_an_episode_given_twice_or_a_folder_that_is_none_is_refused(runs, tmp_path, capsys):
    assert "give each episode once" in _refused([str(runs[0]), str(runs[0]), "--out", str(tmp_path / "x.md")],
                                                 capsys)
    assert "not an evaluate folder" in _refused([str(tmp_path), "--out", str(tmp_path / "x.md")], capsys)
    assert "must be a .md file" in _refused([str(runs[0]), "--out", str(tmp_path / "x.txt")], capsys)


def test_the_shipped_results_page_is_what_its_run_folders_give(tmp_path, monkeypatch):
    from pathlib import Path

    from training.evaluation.results_page import write_results

    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "results.md").read_text()
    command = next(l for l in page.splitlines() if l.startswith("highway-loop report "))
    folders = command.split()[2:command.split().index("--out")]
    title = page.splitlines()[0].removeprefix("# ")
    monkeypatch.chdir(root)  # the page names its folders from the checkout's root
    again = write_results(folders, tmp_path / "results.md", title=title, plot=False)
    assert again == page.replace("![benchmark score per scenario](results_scores.png)\n\n", "")


def test_a_driver_with_several_runs_gets_a_row_per_run(runs, tmp_path):
    """Two model files under one label (two training seeds): the page scores each run alone, with
    the same IQM the pooled score gives a group of that run's episodes only."""
    from training.evaluation.benchmark_score import score_summary

    a, b = runs
    rows = list(csv.DictReader((a / "episodes.csv").open()))
    learned = [dict(r, agent="learned", member=f"models/seed{1 if r['agent'] == 'idm' else 2}.zip")
               for r in rows]  # idm's episodes as one run, fsm's as the other
    folder = tmp_path / "learned"
    folder.mkdir()
    (folder / "summary.json").write_text((a / "summary.json").read_text())
    with (folder / "episodes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(learned)
    page_file = tmp_path / "page.md"
    assert cli.main(["report", str(b), str(folder), "--out", str(page_file), "--no-plots"]) == 0
    page = page_file.read_text()
    assert "## Every run" in page
    for seed, agent in ((1, "idm"), (2, "fsm")):
        line = next(l for l in page.splitlines() if f"`models/seed{seed}.zip`" in l)
        mine = [dict(r, score=float(r["score"])) for r in rows if r["agent"] == agent]
        alone = score_summary(mine, [agent], ["light", "exit-deadline"])["iqm"][agent]["iqm"]
        assert line.startswith("| learned |") and f"| {alone:.3f} [" in line
        done = [int(r["task_success"]) for r in mine if r["task_success"] not in ("", None)]
        assert f"| {sum(done)}/{len(done)} |" in line
