"""reproduce: the smoke preset end to end, stage skipping, the Ray backend, locking."""

import json
import subprocess
import sys

import pytest

from introspect.errors import UsageError
from introspect.experiments.pipeline import DirectoryLock, plan, reproduce
from introspect.experiments.presets import PRESETS


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    result = reproduce("smoke", out, workers=2, progress=False)
    return out, result


def test_smoke_writes_report_summary_and_figures(smoke_dir):
    out, result = smoke_dir
    assert result["failed"] == []
    for f in ("report.html", "report.md", "summary.json"):
        assert (out / f).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["experiment2"]["variants"]) == {"bbrl", "means_fe", "means", "means_logvar", "sample"}
    assert summary["experiment3"] is not None
    assert len(list((out / "figures").glob("*.png"))) >= 5
    assert (out / "figures" / "video.gif").exists()
    html = (out / "report.html").read_text()
    assert "data:image/png;base64" in html and 'src="http' not in html


def test_second_run_skips_everything(smoke_dir):
    out, _ = smoke_dir
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("result.json")}
    assert len(stamps) == 9
    waves = plan(PRESETS["smoke"])
    assert all(job.done(out) for wave in waves for job in wave)
    reproduce("smoke", out, workers=1, progress=False)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("result.json")} == stamps


def test_removed_run_is_redone_alone(smoke_dir):
    out, _ = smoke_dir
    run = out / "runs/exp2/noise_0.00/means/seed_0"
    before = (run / "train.csv").read_bytes()
    other = out / "runs/exp2/noise_0.00/bbrl/seed_0/result.json"
    stamp = other.stat().st_mtime_ns
    for p in run.iterdir():
        p.unlink()
    reproduce("smoke", out, workers=1, progress=False)
    assert (run / "train.csv").read_bytes() == before  # deterministic
    assert other.stat().st_mtime_ns == stamp


def test_other_preset_in_same_dir_is_refused(smoke_dir):
    out, _ = smoke_dir
    with pytest.raises(UsageError, match="different preset"):
        reproduce("quick", out, workers=1, progress=False)


def test_lock_refuses_a_second_holder(tmp_path):
    with DirectoryLock(tmp_path):
        with pytest.raises(UsageError, match="in use by pid"):
            with DirectoryLock(tmp_path):
                pass


def test_ray_backend_smoke(tmp_path):
    pytest.importorskip("ray")
    code = (
        "import json,sys; from introspect.experiments.pipeline import reproduce;"
        "r = reproduce('smoke', sys.argv[1], workers=2, backend='ray', progress=False,"
        " overrides={'exp3_seeds': 0, 'video': False});"
        "print(json.dumps(r))"
    )
    out = tmp_path / "ray"
    r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["failed"] == []
    assert len(list(out.rglob("result.json"))) == 5
    assert (out / "report.html").exists()
