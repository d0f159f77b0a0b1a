import csv
import json

from bike8d.cli import main
from bike8d.metrics.evaluate_files import evaluate_files
from tests.metrics.synthetic_gt import make_gt, perfect_predictions


def _write(tmp_path, gt, preds):
    g, p = tmp_path / "annotations.json", tmp_path / "predictions.json"
    g.write_text(json.dumps(gt))
    p.write_text(json.dumps(preds))
    return str(g), str(p)


def test_eval_writes_spec_keys_and_per_sample_beside_out(tmp_path):
    gt = make_gt(6, seed=3)
    g, p = _write(tmp_path, gt, perfect_predictions(gt)[:5])
    out = tmp_path / "res" / "metrics.json"
    summary = evaluate_files(g, p, str(out))
    m = json.loads(out.read_text())
    assert m["n"] == 6 and m["missing"] == 1
    assert set(m["mae"]) == {"theta_p", "theta_s", "theta_x", "theta_y", "theta_z", "t_x", "t_y", "t_z"}
    assert set(m["ar2d"]) == {"image", "crop"}
    rows = json.loads((tmp_path / "res" / "metrics_per_sample.json").read_text())
    assert len(rows) == 6 and sum(r["matched"] for r in rows) == 5
    assert "missing 1" in summary and "have no prediction" in summary


def test_eval_per_sample_csv_and_cli(tmp_path, capsys):
    gt = make_gt(4, seed=5)
    g, p = _write(tmp_path, gt, perfect_predictions(gt))
    out, ps = tmp_path / "m.json", tmp_path / "errs.csv"
    assert main(["eval", "--gt", g, "--pred", p, "--out", str(out), "--per-sample", str(ps)]) == 0
    assert "eval: n 4, missing 0" in capsys.readouterr().out
    with open(ps) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and float(rows[0]["add_m"]) == 0.0


def test_eval_cli_bad_input_exits_2_naming_the_field(tmp_path, capsys):
    gt = make_gt(3, seed=6)
    preds = perfect_predictions(gt)
    preds[1]["keypoints_3d"] = preds[1]["keypoints_3d"][:5]
    g, p = _write(tmp_path, gt, preds)
    assert main(["eval", "--gt", g, "--pred", p, "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "entry 1 (image_id 2).keypoints_3d: expected shape (11, 3)" in err
    assert main(["eval", "--gt", str(tmp_path / "nope.json"), "--pred", p, "--out", "x.json"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()
