"""The paper tables as data (experiments/*.yaml): schema, Hydra composition of every row, the
paper's numbers against the paper's LaTeX, the run plan and its markers, and a smoke run."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir

from md4all.config import conf_dir
from md4all.experiments import (
    EVAL_CAPS,
    MARKER,
    SMOKE_TRAIN,
    TableError,
    check_plan,
    execute,
    load_table,
    main,
    metrics_path,
    plan,
    run_registry,
    step_state,
    table_paths,
    train_dir,
)

REPO = Path(__file__).resolve().parents[1]
PAPER_TEX = REPO.parent / "shared" / "paper" / "md4all_iccv2023.tex"
TABLE_FILES = sorted((REPO / "experiments").glob("*.yaml"))  # pathlib, not Hydra's glob
TABLES = {path.stem: load_table(path) for path in TABLE_FILES}
REGISTRY = run_registry(TABLES.values())
EXPECTED_TABLES = {
    "table1": "table:main_nuscenes", "table2": "table:main_robotcar", "table3": "table:GANs",
    "ablations-nuscenes": "table:ablations_main_nuscenes",
    "ablations-robotcar": "table:ablation_robotcar", "dense": "table:dense",
    "distributions": "table:distributions", "fully-supervised": "table:fully-sup_nuscenes",
    "nuscenes-extended": "table:ext_main_nuscenes", "nuscenes-40m": "table:40m_nuscenes",
    "nuscenes-40m-extended": "table:ext_40m_nuscenes", "nuscenes-60m": "table:60m_nuscenes",
    "nuscenes-60m-extended": "table:ext_60m_nuscenes", "nuscenes-test": "table:test_nuscenes",
    "robotcar-40m": "table:40m_robotcar", "robotcar-60m": "table:60m_robotcar",
    "robotcar-80m": "table:80m_robotcar",
}


def _compose(name: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(name, overrides=[*overrides, "paths.root_dir=/tmp",
                                        "paths.run_dir=/tmp/run"])


def test_one_file_per_paper_table() -> None:
    assert {p.stem for p in TABLE_FILES} == set(EXPECTED_TABLES)
    assert list(table_paths()) == sorted(EXPECTED_TABLES)
    for name, label in EXPECTED_TABLES.items():
        assert TABLES[name].latex_label == label
        assert yaml.safe_load((REPO / "experiments" / f"{name}.yaml").read_text())["id"] == name


def test_rows_are_ours_or_marked_paper_only() -> None:
    others = {"PackNet", "R4Dyn", "RNW", "DeFeatNet", "ADIDS", "WSGD"}
    for table in TABLES.values():
        for row in table.rows:
            if any(name in row.name for name in others):
                assert not row.ours and "other work" in row.paper_only, (table.id, row.name)
            assert row.ours != (row.paper_only is not None)
    assert all(not row.ours for row in TABLES["dense"].rows)
    assert {r.run.name for r in TABLES["fully-supervised"].our_rows} == {
        "nuscenes/sup_all", "nuscenes/sup_day", "nuscenes/sup_ad_dTr", "nuscenes/sup_ad_dnTr"}
    assert [r.run.train for r in TABLES["table3"].rows] == [
        ("ablation=gan_cyclegan",), ("ablation=gan_forkgan",), ("ablation=gan_degraded_forkgan",)]


def test_runs_shared_between_tables_agree() -> None:
    ours = [(t.id, r) for t in TABLES.values() for r in t.our_rows]
    assert {r.run.name for _, r in ours} == set(REGISTRY)
    assert REGISTRY["nuscenes/A14"].teacher == "nuscenes/A4"
    users = {t for t, r in ours if r.run.name == "nuscenes/A14"}
    assert {"table1", "ablations-nuscenes", "nuscenes-test", "nuscenes-40m"} <= users


def test_conflicting_definitions_are_refused(tmp_path: Path) -> None:
    text = (REPO / "experiments" / "robotcar-40m.yaml").read_text()
    changed = text.replace("train: [ablation=robotcar_AD]", "train: [ablation=robotcar_DD]")
    path = tmp_path / "robotcar-40m.yaml"
    path.write_text(changed)
    with pytest.raises(TableError, match="robotcar/AD.*defined differently"):
        run_registry([TABLES["robotcar-60m"], load_table(path)])
    path.write_text(text.replace("teacher: robotcar/baseline", "teacher: robotcar/nope"))
    with pytest.raises(TableError, match="teacher 'robotcar/nope'"):
        run_registry([load_table(path)])


@pytest.mark.parametrize(("edit", "message"), [
    (("paper: [0.1181, ", "paper: [", 1), "must hold 8 numbers"),
    (("mode: pp\n", "mode: gt\n", 1), "mode 'gt'"),
    (("run: robotcar/md2", "run: md2", 1), "robotcar/<id>"),
    (("{group: night, metric: a1}", "{group: night, metric: d1}", 1), "metric 'd1'"),
    (("id: robotcar-40m", "id: other", 1), "must equal the file name"),
])
def test_schema_errors_name_the_file(tmp_path: Path, edit: tuple, message: str) -> None:
    text = (REPO / "experiments" / "robotcar-40m.yaml").read_text()
    path = tmp_path / "robotcar-40m.yaml"
    path.write_text(text.replace(*edit))
    with pytest.raises(TableError, match=re.escape(message)) as info:
        load_table(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("run", sorted(REGISTRY))
def test_run_config_composes(run: str) -> None:
    spec = REGISTRY[run]
    teacher = [f"method.teacher=/tmp/{spec.teacher}"] if spec.teacher else []
    cfg = _compose("train", [f"dataset={spec.dataset}", *spec.train, *teacher])
    assert cfg.dataset.name == spec.dataset
    assert ("teacher" in cfg.method.keys()) == (spec.teacher is not None)
    if spec.teacher:
        assert cfg.method.teacher == f"/tmp/{spec.teacher}"
    # the smoke variant of the same run composes on the synthetic world
    smoke = _compose("train", [*spec.train, *teacher, *SMOKE_TRAIN])
    assert smoke.dataset.name == "synthetic" and smoke.trainer.max_steps == 2


def _evaluations() -> list[tuple[str, str]]:
    seen = {}
    for table in TABLES.values():
        for row in table.our_rows:
            seen[(row.run.name, row.evaluation.folder)] = row
    return sorted(seen)


@pytest.mark.parametrize(("run", "folder"), _evaluations())
def test_evaluation_config_composes(run: str, folder: str) -> None:
    row = next(r for t in TABLES.values() for r in t.our_rows
               if (r.run.name, r.evaluation.folder) == (run, folder))
    step = next(s for s in plan(TABLES[next(t.id for t in TABLES.values() if row in t.rows)],
                                Path("/tmp/exp"), registry=REGISTRY)
                if s.kind == "evaluate" and s.directory.name == folder and s.run.name == run)
    cfg = _compose("evaluate", list(step.overrides))
    assert cfg.dataset.name == row.run.dataset and cfg.split == row.evaluation.split
    assert list(cfg.eval.caps) == list(EVAL_CAPS)
    if row.evaluation.variant == "no-daytime-norm":
        assert cfg.eval.normalization.mode == "dataset"


def _latex_tables() -> str:
    if not PAPER_TEX.is_file():
        pytest.skip(f"the paper's LaTeX is not at {PAPER_TEX}")
    return PAPER_TEX.read_text()


def latex_rows(tex: str, label: str, n_numbers: int) -> list[list[float]]:
    """The numbers of the rows of the table labelled ``label`` (after \\midrule, commented rows
    dropped), the last ``n_numbers`` cells of each row, formatting macros removed."""
    end = tex.index(f"\\label{{{label}}}")
    body = tex[tex.rindex("\\begin{table", 0, end):end]
    body = body[body.index("\\midrule"):]
    rows = []
    for line in body.splitlines():
        line = line.strip()
        if line.startswith("%") or "&" not in line:
            continue
        cells = line.split("\\\\")[0].split("&")[-n_numbers:]
        rows.append([float(re.sub(r"\\(textbf|underline|dotuline)\{|\}", "", c).strip())
                     for c in cells])
    return rows


@pytest.mark.parametrize("name", sorted(EXPECTED_TABLES))
def test_paper_numbers_match_the_latex(name: str) -> None:
    tex = _latex_tables()
    table = TABLES[name]
    expected = latex_rows(tex, table.latex_label, len(table.columns))
    assert len(table.rows) == len(expected), f"{name}: {len(table.rows)} rows vs LaTeX"
    for row, numbers in zip(table.rows, expected, strict=True):
        assert list(row.paper) == numbers, (name, row.name)


def test_latex_parser_reads_a_known_row() -> None:
    rows = latex_rows(_latex_tables(), "table:main_nuscenes", 9)
    assert rows[-3] == [0.1366, 6.452, 84.61, 0.1921, 8.507, 71.07, 0.1414, 7.228, 80.98]


def test_plan_orders_teachers_first_and_shares_evaluations(tmp_path: Path) -> None:
    steps = plan(TABLES["ablations-robotcar"], tmp_path, registry=REGISTRY)
    trains = [s.run.name for s in steps if s.kind == "train"]
    assert trains.index("robotcar/baseline") < trains.index("robotcar/DD")
    assert len(trains) == len(set(trains)) == 4
    evals = [s.directory for s in steps if s.kind == "evaluate"]
    assert evals == sorted(set(evals), key=evals.index)  # one evaluation per folder
    assert tmp_path / "robotcar/DD/eval/test-no-daytime-norm" in evals
    dd = next(s for s in steps if s.kind == "train" and s.run.name == "robotcar/DD")
    assert f"method.teacher={train_dir(tmp_path, 'robotcar/baseline')}" in dd.overrides
    assert dd.command().startswith("python -m md4all.train dataset=robotcar ablation=robotcar_DD")
    # a GAN row needs the baseline of another table: it is planned as its teacher
    gan = plan(TABLES["table3"], tmp_path, registry=REGISTRY, only=["robotcar/gan_forkgan"])
    assert [s.run.name for s in gan] == ["robotcar/baseline", "robotcar/gan_forkgan",
                                         "robotcar/gan_forkgan"]
    smoke = plan(TABLES["table2"], tmp_path, smoke=True, registry=REGISTRY)
    assert all("dataset=synthetic" in s.overrides for s in smoke)
    assert not any(o.startswith("dataset=robotcar") for s in smoke for o in s.overrides)


def test_markers_guard_the_run_folders(tmp_path: Path) -> None:
    step = plan(TABLES["table2"], tmp_path, registry=REGISTRY)[0]
    assert step_state(step) == "todo"
    step.directory.mkdir(parents=True)
    with pytest.raises(FileExistsError, match="interrupted"):
        step_state(step)
    (step.directory / MARKER).write_text(json.dumps(
        {"identity": list(step.identity), "finished": "2030-01-01T00:00:00+00:00"}))
    assert step_state(step) == "done"
    (step.directory / MARKER).write_text(json.dumps(
        {"identity": ["dataset=robotcar", "method=baseline"], "finished": "x"}))
    with pytest.raises(FileExistsError, match="remove the folder"):
        step_state(step)


def test_check_plan_reports_missing_configs(tmp_path: Path) -> None:
    text = (REPO / "experiments" / "robotcar-40m.yaml").read_text()
    path = tmp_path / "robotcar-40m.yaml"
    path.write_text(text.replace("ablation=robotcar_AD", "ablation=no_such_row"))
    table = load_table(path)
    with pytest.raises(TableError, match="train robotcar/AD: .*no_such_row"):
        check_plan(plan(table, tmp_path, registry=run_registry([table])))
    with pytest.raises(TableError, match="not runs of"):
        plan(table, tmp_path, registry=run_registry([table]), only=["robotcar/none"])


def test_cli_list_and_dry_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "table1", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "PackNet-SfM (Mv, d): paper only" in out
    assert str(metrics_path(tmp_path, TABLES["table1"].rows[-1])) in out
    assert main(["run", "table1", "--dry-run", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("[todo] python -m md4all.train") == 7
    assert out.count("[todo] python -m md4all.evaluate") == 7
    assert not any(tmp_path.iterdir())  # a dry run touches nothing
    assert main(["run", "table2", "--root", str(tmp_path), "--dry-run", "trainer.devices=1",
                 "--run", "robotcar/DD", "seed=7"]) == 0  # overrides before and after options
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[todo]")]
    assert len(lines) == 3 and all("trainer.devices=1 seed=7" in line for line in lines)
    with pytest.raises(SystemExit):
        main(["run", "table2", "--bogus"])
    assert main(["run", "dense", "--root", str(tmp_path)]) == 0
    assert "nothing to run" in capsys.readouterr().out


@pytest.mark.slow
def test_smoke_run_and_report(tiny_world: Path, tmp_path: Path,
                              monkeypatch: pytest.MonkeyPatch) -> None:
    """A two-row table (a baseline and its DD student) through training, evaluation, report."""
    from md4all.report import main as report_main

    monkeypatch.setenv("MD4ALL_DATA_DIR", str(tiny_world.parents[1]))
    text = (REPO / "experiments" / "robotcar-40m.yaml").read_text()
    data = yaml.safe_load(text)
    data["rows"] = [data["rows"][1], data["rows"][3]]  # baseline, md4all-DD
    path = tmp_path / "robotcar-40m.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    table = load_table(path)
    root = tmp_path / "runs"
    steps = plan(table, root, smoke=True, registry=run_registry([table]))
    execute(steps)
    assert [step_state(s) for s in steps] == ["done"] * 4
    for row in table.rows:
        metrics = json.loads(metrics_path(root, row).read_text())
        assert "pp/40m/night/abs_rel" in metrics and "pp_med/80m/all/a1" in metrics
    again = execute(steps)  # finished steps are skipped
    assert all(line.startswith("[done]") for line in again)
    monkeypatch.setenv("MD4ALL_EXPERIMENTS_DIR", str(tmp_path))
    assert report_main(["robotcar-40m", "--root", str(root)]) == 0
