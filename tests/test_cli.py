"""The jaxnav command: every option documented, one-line errors, and what each command writes."""

import argparse

import pytest
from PIL import Image

import jaxnav
from jaxnav import cli, sweep

TINY = jaxnav.PlannerConfig(rule="sequential", num_durations=8)


@pytest.fixture(autouse=True)
def tiny_variant(monkeypatch):
    """A cheap planner variant, the same config object as the sweep tests compile."""
    monkeypatch.setitem(sweep.VARIANTS, "tiny", TINY)


def subparsers():
    (action,) = [a for a in cli.parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


@pytest.mark.parametrize("command", ["demo", "run", "sweep", "bench"])
def test_help_explains_every_option(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main([command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for action in subparsers()[command]._actions:
        assert action.help, f"{command}: {action.dest} has no help"
        for option in action.option_strings or [action.dest]:
            assert option in text


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["run", "paper-fig4a", "--sigma", "-1"], "--sigma: must be finite and > 0, got -1"),
        (["run", "paper-fig4a", "--sigma", "abc"], "--sigma: 'abc' is not a number"),
        (["run", "paper-fig4a", "--seed", "1.5"], "--seed: '1.5' is not an integer"),
        (["run", "paper-fig4a", "--variant", "fast"], "unknown variant 'fast'"),
        (["sweep", "--seeds", "0"], "--seeds: must be >= 1, got 0"),
        (["sweep", "--sigmas"], "expected at least one argument"),
        (["sweep", "--workers", "0"], "--workers: must be >= 1, got 0"),
        (["sweep", "--workers", "2", "--scheduler", "tcp://h:1"], "not allowed with argument"),
        (["fly"], "invalid choice: 'fly'"),
        ([], "the following arguments are required: COMMAND"),
    ],
)
def test_bad_options_give_one_line(argv, match, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    line = one_error_line(capsys)
    assert line.startswith("jaxnav") and match in line and "--help" in line


def test_bad_scenario_files_give_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    assert cli.main(["run", str(bad)]) == 2
    line = one_error_line(capsys)
    assert line.startswith("jaxnav: error:") and "bad.toml" in line
    assert cli.main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in one_error_line(capsys)
    # a bad table of the richer worlds: one line naming its TOML path, and nothing written
    polygon = tmp_path / "polygon.toml"
    polygon.write_text(
        bad.read_text().replace("name = [unclosed\n", "")
        + "[start]\npose = [0, 0, 0]\nstd = [0.1, 0.1, 0.1]\n[goal]\npose = [5, 0, 0]\n"
        + "[noise]\nactuator_std = [0.1, 0.1]\nsensor_std = [0.1, 0.1, 0.1]\n"
        + "[obstacles]\npolygons = [[[2, -1], [3, 1], [3, -1], [2, 1]]]\n"
    )
    out = tmp_path / "out"
    assert cli.main(["run", str(polygon), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "polygon.toml" in line and "obstacles.polygons[0] intersects itself" in line
    assert not out.exists()


def test_sweep_into_a_foreign_folder_gives_one_line_and_touches_nothing(tmp_path, capsys):
    (tmp_path / sweep.EPISODES).write_text("my,own,data\n")
    argv = ["sweep", "--out", str(tmp_path), "--variants", "tiny", "--quiet"]
    assert cli.main(argv) == 2
    assert "refusing to overwrite" in one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == [sweep.EPISODES]
    assert (tmp_path / sweep.EPISODES).read_text() == "my,own,data\n"


def test_sweep_writes_rows_summary_and_plots_then_resumes(tmp_path, capsys):
    argv = ["sweep", "--out", str(tmp_path), "--scenarios", "paper-fig5", "--variants", "tiny"]
    argv += ["--sigmas", "0.1", "0.3", "--seeds", "5", "--chunk", "2", "--max-steps", "8"]
    argv += ["--paths", "2"]
    assert cli.main(argv) == 0
    out = capsys.readouterr()
    assert "sweep" in out.err  # the progress bar
    table = (tmp_path / sweep.SUMMARY_TXT).read_text()
    assert table in out.out and table.count("paper-fig5") == 2
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {
        sweep.MANIFEST,
        sweep.EPISODES,
        sweep.SUMMARY_CSV,
        sweep.SUMMARY_TXT,
        "rates.png",
        "path_length.png",
        "paths.png",
    }
    rows = (tmp_path / sweep.EPISODES).read_bytes()
    assert rows.count(b"\n") == 1 + 10
    assert cli.main([*argv, "--quiet"]) == 0  # a re-run resumes: nothing new to run
    assert (tmp_path / sweep.EPISODES).read_bytes() == rows
    assert capsys.readouterr().err == ""


def test_run_and_demo_write_their_figures(tmp_path, capsys):
    argv = ["run", "paper-fig4a", "--variant", "tiny", "--sigma", "0.1", "--seed", "2"]
    assert cli.main([*argv, "--out", str(tmp_path), "--gif"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("paper-fig4a: ") and " steps, path " in lines[0]
    stem = tmp_path / "run-paper-fig4a-tiny-seed2"
    steps = int(lines[0].split(" after ")[1].split()[0])
    with Image.open(stem.with_suffix(".gif")) as gif:
        assert gif.n_frames == steps + 1
    with Image.open(stem.with_suffix(".png")) as png:
        assert png.size[0] > png.size[1] > 300
    assert cli.main(["demo", "--variant", "tiny", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:2]] == ["paper-fig4a", "paper-fig4b"]
    assert (tmp_path / "demo.png").is_file()


def test_run_draws_an_mppi_episode_without_a_first_plan(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sweep.VARIANTS, "mppi-tiny", jaxnav.MPPIConfig(rollouts=64))
    argv = ["run", "paper-fig5", "--variant", "mppi-tiny", "--max-steps", "4"]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 0
    line, wrote = capsys.readouterr().out.splitlines()
    assert line.startswith("paper-fig5: ") and " steps, path " in line
    figure = tmp_path / "run-paper-fig5-mppi-tiny-seed0.png"
    assert wrote == f"wrote {figure}"
    with Image.open(figure) as png:
        assert png.size[0] > png.size[1] > 300


def test_bench_outside_a_checkout_gives_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(cli, "__file__", str(tmp_path / "jaxnav" / "cli.py"))
    assert cli.main(["bench", "belief"]) == 2
    assert "needs a source checkout" in one_error_line(capsys)
