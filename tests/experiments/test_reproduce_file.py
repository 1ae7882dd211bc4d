"""`kilotwin reproduce FILE`: a user's own scenario file, --trials, and a --set sweep."""

import pytest

from kilotwin.cli import main
from kilotwin.experiments.reproduce import results
from kilotwin.experiments.reproduce.trials import Settings, parse_set, plan, trial_seed

SOFT = (
    'base = "straight"\nname = "soft"\nduration_s = 4\n\n[lattice]\nrows = 2\ncols = 2\n'
    'links = "spring"\n'
)


@pytest.fixture
def soft(tmp_path):
    path = tmp_path / "soft.toml"
    path.write_text(SOFT)
    return path


def test_a_sweep_of_a_scenario_file_gives_one_variant_per_value(soft, tmp_path):
    out = tmp_path / "sweep"
    argv = ["reproduce", str(soft), "--trials", "2", "--set", "lattice.stiffness_n_per_m=0.2,0.6,2"]
    argv += ["--set", "noise.actuation_noise_std=0", "--workers", "0", "--quiet"]
    assert main([*argv, "--out", str(out)]) == 0
    rows = results.read_table(out / results.TABLE)
    assert len(rows) == 6
    by_k = {}
    for r in rows:
        by_k.setdefault(r["stiffness_n_per_m"], []).append(r)
        assert r["key"] == f"soft-2x2-{r['variant']}-{r['trial']:03d}"
        assert r["seed"] == trial_seed(0, "soft", 2, 2, r["trial"], r["variant"])
        assert r["time_limit_s"] == 4.0 and r["fidelity"] == "planar"
    assert sorted(by_k) == [0.2, 0.6, 2.0] and all(len(v) == 2 for v in by_k.values())
    saved = results.load_scenario(out, rows[0])
    assert saved.noise.actuation_noise_std == 0.0  # the fixed --set, in every trial
    report = (out / "report.md").read_text()
    assert "## Results by swept value" in report and "lattice.stiffness_n_per_m=0.6" in report
    assert (out / "figures" / "sweep_success_percent_speed_cm_per_s.png").is_file()
    # the canonical command in the report runs again to the same folder: nothing to do
    command = report.split("```\n")[1].strip().split()[1:]
    assert main([*command, "--quiet"]) == 0
    assert len(results.read_table(out / results.TABLE)) == 6


def test_a_file_without_a_sweep_runs_its_own_size_and_the_trials_asked(soft, tmp_path):
    settings = Settings("soft", fidelity=None, scenario_file=str(soft), scenario_text=SOFT)
    specs = plan(settings, trials=3)
    assert [s.key for s in sorted(specs, key=lambda s: s.key)] == [
        "soft-2x2-000",
        "soft-2x2-001",
        "soft-2x2-002",
    ]
    assert len(plan(settings)) == 5  # FILE_TRIALS by default


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--set", "lattice.stifness_n_per_m=1,2"], "did you mean 'stiffness_n_per_m'"),
        (["--set", "lattice.rows=2,3", "--set", "seed=1,2"], "only one key may take several"),
        (["--set", "lattice.stiffness_n_per_m=soft,hard"], "lattice.stiffness_n_per_m"),
    ],
)
def test_bad_sets_fail_before_any_trial_naming_the_key(soft, tmp_path, extra, needle, capsys):
    argv = ["reproduce", str(soft), "--trials", "1", *extra, "--workers", "0", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "bad")]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "bad" / "trials").exists()


def test_an_unknown_experiment_is_named_and_a_sweep_of_a_protocol_with_variants_refused(
    tmp_path, capsys
):
    assert main(["reproduce", "stright", "--out", str(tmp_path / "x")]) == 2
    assert "did you mean 'straight'" in capsys.readouterr().err
    argv = ["reproduce", "stiffness", "--set", "seed=1,2", "--out", str(tmp_path / "y")]
    assert main(argv) == 2
    assert "sweep with --variants" in capsys.readouterr().err
    with pytest.raises(ValueError):
        parse_set("lattice.rows")


def test_a_scenario_files_relative_paths_are_read_beside_it(tmp_path, monkeypatch):
    """As for `run FILE`: reproduce reads a scenario file's params_file from its folder."""
    from kilotwin.cli import main
    from kilotwin.controllers.rule_params import RuleParams

    folder = tmp_path / "study"
    folder.mkdir()
    RuleParams().to_file(folder / "thresholds.toml")
    (folder / "soft.toml").write_text(
        'base = "straight"\nparams_file = "thresholds.toml"\n[lattice]\nrows = 2\ncols = 2\n'
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    argv = ["reproduce", str(folder / "soft.toml"), "--trials", "1", "--duration", "2"]
    assert main([*argv, "--workers", "0", "--quiet", "--out", "out"]) == 0
