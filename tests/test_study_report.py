"""`python -m egoflow.evaluation.study_report`: the study's tables from evaluation folders."""

import csv
import json

import pytest

from egoflow.evaluation import study_report as report


def _evaluation(folder, epe3d, rle=0.3, losses=None):
    folder.mkdir(parents=True)
    metrics = {"EPE3D": epe3d, "Acc3DS": 0.1, "ROE": 2.0, "RLE": rle}
    (folder / "metrics.json").write_text(json.dumps({"metrics": metrics, "seconds_per_pair": 0.5}))
    with open(folder / "per_pair.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["pair", "EPE3D"])
        writer.writeheader()
        writer.writerows([{"pair": 0, "EPE3D": epe3d - 0.1}, {"pair": 1, "EPE3D": epe3d + 0.1}])
    if losses is not None:
        log = folder.parent / "logs" / "metrics.csv"
        log.parent.mkdir()
        with open(log, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["step", "train/loss_total"])
            writer.writeheader()
            writer.writerows({"step": i, "train/loss_total": v} for i, v in enumerate(losses))


def _study(root):
    _evaluation(root / "ft-hybrid-k5" / "test", 0.5, losses=[3.0, 2.0])
    _evaluation(root / "ft-hybrid-k5-seed1" / "test", 0.7, rle=0.5, losses=[3.0, 2.5])
    _evaluation(root / "ft-self-k1" / "test", 0.9, losses=[1.0, 0.9])
    _evaluation(root / "ft-hybrid-k5-lr1e-4" / "test", 0.8)
    _evaluation(root / "icp", 0.4)


def test_table4_grid_averages_seeds_and_marks_rows_not_run(tmp_path):
    _study(tmp_path)
    lines = report.table4_grid(report.collect(tmp_path)).splitlines()
    assert lines[0] == "| EPE3D | total flow | decomposed K=1 | decomposed K=5 |"  # no converging run: no column
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in lines[2:]}
    assert rows["hybrid"] == ["not run", "not run", "0.600 (2 seeds)"]
    assert rows["self"] == ["not run", "0.900", "not run"]
    assert rows["full"] == ["not run"] * 3
    assert rows["icp (baseline)"][0] == "0.400"
    assert not any("lr1e-4" in line for line in lines)  # not a Table 4 cell


def test_table4_grid_reads_the_study_rows_and_run_folders_of_the_flat_layout(tmp_path):
    _evaluation(tmp_path / "hybrid-k5" / "test", 0.5)           # studies/*/hybrid-k5
    _evaluation(tmp_path / "hybrid-k5-seed1" / "test", 0.7)
    _evaluation(tmp_path / "self-total" / "test", 0.9)
    _evaluation(tmp_path / "full-k5-conv" / "test", 0.3)
    _evaluation(tmp_path / "cpu-full-k1" / "test", 0.6)         # a run folder named by a flat name
    _evaluation(tmp_path / "hybrid-k5-moments" / "test", 0.1)   # not a Table 4 cell
    lines = report.table4_grid(report.collect(tmp_path)).splitlines()
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in lines[2:]}
    assert rows["hybrid"] == ["not run", "not run", "0.600 (2 seeds)", "not run"]
    assert rows["self"] == ["0.900", "not run", "not run", "not run"]
    assert rows["full"] == ["not run", "0.600", "not run", "0.300"]


def test_seeds_table_lists_each_seed_mean_and_spread(tmp_path):
    _study(tmp_path)
    text = report.seeds_table(report.collect(tmp_path))
    epe = next(line for line in text.splitlines() if "| EPE3D |" in line)
    assert epe.startswith("| ft-hybrid-k5 |")
    assert "0.5000 / 0.7000 (seeds 0, 1)" in epe and epe.endswith("| 0.6000 | 0.2000 |")
    rle = next(line for line in text.splitlines() if "| RLE |" in line)
    assert rle.endswith("| 0.4000 | 0.2000 |")
    assert "ft-self-k1" not in text  # one seed only


def test_main_writes_every_table_and_the_loss_panels(tmp_path, capsys):
    _study(tmp_path)
    report.main(tmp_path)
    for name in ("table.md", "table4.md", "seeds.md", "epe3d_histograms.png", "loss_curves.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "ft-hybrid-k5-lr1e-4" in (tmp_path / "table.md").read_text()
    assert "0.600 (2 seeds)" in capsys.readouterr().out


def test_running_mean_averages_consecutive_logs_at_the_window_end():
    points = [(0, 1.0), (10, 3.0), (20, 5.0), (30, 7.0)]
    assert report.running_mean(points, 2) == [(10, 2.0), (20, 4.0), (30, 6.0)]
    assert report.running_mean(points, 1) == points
    assert report.running_mean(points[:1], 3) == points[:1]  # too short to average: as logged


def _log(folder, rows):
    (folder / "logs").mkdir(parents=True)
    with open(folder / "logs" / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["step", "train/loss_total", "train/grad_norm_pose"])
        writer.writeheader()
        writer.writerows(rows)


def test_variant_curves_pair_runs_by_setting_and_refuse_a_root_without_them(tmp_path):
    import pytest

    for setting in ("full-k2-s0", "hybrid-k5-s0", "self-k5-s0"):
        for variant, scale in (("constant", 1.0), ("lattice_gradient", 2.0)):
            _log(tmp_path / f"{setting}-{variant}", [{"step": s, "train/loss_total": scale / (s + 1),
                                                      "train/grad_norm_pose": scale} for s in range(20)])
    assert [p for p, _ in report.read_curve(tmp_path / "self-k5-s0-constant" / "logs" / "metrics.csv",
                                            "train/loss_total")] == list(range(20))
    path = tmp_path / "curves.png"
    report.plot_variant_curves(tmp_path, path, ("constant", "lattice_gradient"), per_row=2)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no run named <setting>-a\\|b"):
        report.plot_variant_curves(tmp_path, tmp_path / "none.png", ("a", "b"))


def test_run_curves_draw_training_and_validation_terms_with_baselines(tmp_path):
    import pytest

    for name, scale in (("a", 1.0), ("b", 2.0)):
        folder = tmp_path / name
        (folder / "logs").mkdir(parents=True)
        with open(folder / "logs" / "metrics.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["step", "train/loss_total", "val/EPE3D"])
            writer.writeheader()
            writer.writerows({"step": s, "train/loss_total": scale / (s + 1)} for s in range(30))
            writer.writerows({"step": s, "val/EPE3D": scale / s} for s in (10, 20, 30))
    path = tmp_path / "curves.png"
    report.plot_run_curves({"a": tmp_path / "a", "b": tmp_path / "b"}, path, ("train/loss_total", "val/EPE3D"),
                           baselines={"ICP": {"EPE3D": 0.1}})
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no training log: .*nope"):
        report.plot_run_curves({"x": tmp_path / "nope"}, tmp_path / "x.png")


def test_collect_reads_the_named_evaluation_and_its_baselines(tmp_path):
    _evaluation(tmp_path / "cpu-self-total" / "test", 0.9)
    _evaluation(tmp_path / "cpu-self-total" / "test-8192", 0.8)
    _evaluation(tmp_path / "icp", 0.42)
    _evaluation(tmp_path / "icp-8192", 0.40)
    at_8192 = {r.name: r.means["EPE3D"] for r in report.collect(tmp_path, "test-8192")}
    assert at_8192 == {"cpu-self-total": 0.8, "icp": 0.40}
    lines = report.table4_grid(report.collect(tmp_path, "test-8192")).splitlines()
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in lines[2:]}
    assert rows["self"][0] == "0.800" and rows["icp (baseline)"][0] == "0.400"
    (tmp_path / "cpu-self-total" / "test" / "metrics.json").write_text(json.dumps({"metrics": {"EPE3D": 0.9}}))
    roe = report.table4_grid(report.collect(tmp_path), "ROE").splitlines()
    self_row = next(line for line in roe if line.startswith("| self |"))
    assert [c.strip() for c in self_row.split("|")[2:-1]] == ["–", "not run", "not run"]  # total flow: no pose
    at_512 = {r.name: r.means["EPE3D"] for r in report.collect(tmp_path)}
    assert at_512["cpu-self-total"] == 0.9 and at_512["icp"] == 0.42


def _per_pair(folder, values):
    folder.mkdir(parents=True)
    with open(folder / "per_pair.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["pair_id", "RLE"])
        writer.writeheader()
        writer.writerows({"pair_id": pair, "RLE": value} for pair, value in values.items())


def test_errors_by_motion_size_group_the_pairs_by_their_true_motion(tmp_path):
    # Zero motion's RLE is each pair's true translation; the model has a floor of 0.2 m on the small ones.
    zero = {"a": 0.9, "b": 0.05, "c": 0.1, "d": 0.6}
    model = {"a": 0.3, "b": 0.2, "c": 0.2, "d": 0.1}
    _per_pair(tmp_path / "zero", zero)
    _per_pair(tmp_path / "model", model)
    rows = report.by_motion_size(tmp_path / "model", tmp_path / "zero", groups=2).splitlines()[2:]
    assert [[cell.strip() for cell in row.strip("|").split("|")] for row in rows] == [
        ["0.050–0.100", "2", "0.200", "0.075", "2.67"],   # b, c
        ["0.600–0.900", "2", "0.200", "0.750", "0.27"],   # d, a
    ]
    _per_pair(tmp_path / "other", {"a": 0.1})
    with pytest.raises(ValueError, match="scored different pairs"):
        report.by_motion_size(tmp_path / "other", tmp_path / "zero")
