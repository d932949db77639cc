"""A command given bad input, or meeting a machine fault, fails loudly and cleanly: exit 2 (bad input) or 1
(the machine), one line on stderr and no traceback, before any long work, nothing overwritten or lost."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CLI, ROOT, SRC, _as_nobody, copy_run, main, one_line, refused, run_cli, snapshot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


# ----------------------------------------------------------------------------- the machine: no permission, no space
@pytest.mark.skipif(not ROOT, reason="drops root's permission override in a child")
def test_unwritable_output_folder_is_one_line_exit_1_before_work(art, scratch):
    locked = scratch / "ro"
    locked.mkdir()
    os.chmod(locked, 0o555)
    env = {"HOME": str(scratch), "MPLCONFIGDIR": str(scratch / "mpl")}
    cases = [
        ["train-choreographer", "--out", locked / "run", "--variant", "bbrl", "--episodes", "4", "--eval-every", "2"],
        ["train-behaviours", "--out", locked / "b", "--episodes", "2", "2", "2"],
        ["collect-activations", "--out", locked / "a.npz", "--episodes", "2"],
        ["train-vae", "--data", art / "data.npz", "--out", locked / "v.pt", "--epochs", "1"],
        ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", locked / "t.png"],
        ["render", "--out", locked / "x.gif"],
        ["reproduce", "--preset", "smoke", "--out", locked / "sweep"],
    ]
    for args in cases:
        t = time.time()
        r = run_cli(*args, "--json", preexec_fn=_as_nobody, env=env)
        refused(r, 1, "permission denied")
        assert time.time() - t < 30  # refused before the work
    assert list(locked.iterdir()) == []


def _in_private_mount(tmp: Path, opts: str, *args) -> subprocess.CompletedProcess:
    """Run the CLI with a fresh tmpfs (mount options ``opts``) on ``tmp``, in a private mount
    namespace (gone with the process); prints what the tmpfs holds afterwards."""
    script = 'mount -t tmpfs -o "$1" tmpfs "$2" || exit 99; shift 2; "$@"; rc=$?; ls -A "$TMPFS"; exit $rc'
    env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1", "TMPFS": str(tmp)}
    return subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", opts, str(tmp),
                           *CLI, *[str(a) for a in args]], capture_output=True, text=True, timeout=600, env=env)


@pytest.mark.skipif(not ROOT or shutil.which("unshare") is None, reason="needs root to mount a tmpfs")
def test_read_only_filesystem_and_full_disk_are_one_line_exit_1(art, scratch):
    mnt = scratch / "mnt"
    mnt.mkdir()
    r = _in_private_mount(mnt, "ro", "train-vae", "--data", art / "data.npz", "--out", mnt / "v.pt", "--epochs", "1",
                          "--json")
    if r.returncode == 99:
        pytest.skip("cannot mount a tmpfs here")
    assert r.returncode == 1 and "read-only" in r.stderr.lower() and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for args in (["train-vae", "--data", art / "data.npz", "--out", mnt / "v.pt", "--epochs", "1"],
                 ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", mnt / "t.png",
                  "--max-points", "100"],
                 ["train-choreographer", "--out", mnt / "run", "--variant", "bbrl", "--episodes", "2",
                  "--eval-every", "2", "--eval-episodes", "1"],
                 ["train-behaviours", "--out", mnt / "b", "--episodes", "2", "2", "2"],
                 ["collect-activations", "--out", mnt / "a.npz", "--episodes", "2"],
                 ["render", "--out", mnt / "x.gif"],
                 ["reproduce", "--preset", "smoke", "--out", mnt / "sweep", "--workers", "1"]):
        r = _in_private_mount(mnt, "size=4k", *args, "--json")  # the model, the PNG, the checkpoint do not fit
        assert r.returncode == 1, r.stderr
        one_line(r.stderr, "no space left")
        assert ".tmp" not in r.stdout  # no half-written temp file left behind


# ----------------------------------------------------------------------------- bad values and bad files
@pytest.mark.parametrize("args,needle", [
    (["train-choreographer", "--out", "{s}/r", "--variant", "bbrl", "--seed", str(2**63 + 1)], "seed"),
    (["train-vae", "--data", "{a}/data.npz", "--out", "{s}/v.pt", "--seed", str(2**64)], "seed"),
    (["tsne", "--data", "{a}/data.npz", "--vae", "{a}/vae.pt", "--out", "{s}/t.png", "--seed", str(2**32)], "seed"),
    (["tsne", "--data", "{a}/data.npz", "--vae", "{a}/vae.pt", "--out", "{s}/t.png", "--max-points", "1"],
     "at least"),
    (["train-choreographer", "--out", "{s}/r", "--variant", "bbrl", "--episodes", "1000000000000"], "limit"),
    (["collect-activations", "--out", "{s}/a.npz", "--episodes", "100000000"], "limit"),
    (["reproduce", "--out", "{s}/x", "--workers", "100000"], "limit"),
    (["render", "--out", "{s}/x.gif", "--episode", "-1"], "at least"),
])
def test_bad_values_are_one_line(art, scratch, args, needle):
    refused(main(*[a.format(s=scratch, a=art) for a in args]), 2, needle)
    assert list(scratch.iterdir()) == []


def test_labels_shaped_n_by_1(art, scratch):
    d = dict(np.load(art / "data.npz"))
    d["labels"] = d["labels"][:, None]
    np.savez(scratch / "bad.npz", **d)
    refused(main("train-vae", "--data", scratch / "bad.npz", "--out", scratch / "v.pt"), 2, "labels")
    refused(main("tsne", "--data", scratch / "bad.npz", "--vae", art / "vae.pt", "--out", scratch / "t.png"), 2,
            "labels")
    assert sorted(p.name for p in scratch.iterdir()) == ["bad.npz"]


def test_config_json_of_a_list(art, scratch):
    shutil.copy(art / "vae.pt", scratch / "vae.pt")
    (scratch / "vae.json").write_text("[]\n")
    refused(main("train-choreographer", "--out", scratch / "r", "--variant", "means", "--vae", scratch / "vae.pt",
                 "--episodes", "2", "--eval-every", "2"), 2, "JSON list")
    refused(main("tsne", "--data", art / "data.npz", "--vae", scratch / "vae.pt", "--out", scratch / "t.png"), 2,
            "JSON list")
    run = copy_run(art, scratch / "run")
    (run / "config.json").write_text("[]\n")
    refused(main("train-choreographer", "--out", run, "--variant", "bbrl", "--episodes", "12", "--eval-every", "6",
                 "--eval-episodes", "1"), 2, "not a run config")
    refused(main("render", "--run", run, "--out", scratch / "x.gif"), 2, "not a run config")
    assert not (scratch / "x.gif").exists() and not (scratch / "r").exists()


def test_bare_introspect_is_one_line_on_stderr():
    r = run_cli()
    assert r.returncode == 2 and r.stdout == ""
    one_line(r.stderr, "choose a command")


# ----------------------------------------------------------------------------- fuzz: any bad path, name or value
NAME = st.text(alphabet="abcXYZ019-_ .é€", min_size=1, max_size=12).filter(lambda s: s.strip(" .") and "/" not in s)


@st.composite
def bad_command(draw, art: Path, scratch: Path, outside: Path):
    """A command whose arguments hold at least one thing it must refuse: a path that is missing, a
    folder, a FIFO, garbage, another artifact, a name colliding with its own files; or a bad value."""
    name = draw(NAME)
    garbage = outside / "garbage.bin"
    fifo = outside / "fifo"
    bad_in = draw(st.sampled_from([scratch / "missing" / name, outside, garbage, fifo, outside / "empty",
                                   outside / "list.json"]))
    bad_out = draw(st.sampled_from([outside, fifo, garbage / name, Path("/dev/null"), art / "data.npz",
                                    art / "vae.pt", art / "run" / "eval.csv"]))
    bad_int = draw(st.sampled_from(["0", "-1", "x", "1e3", "", str(2**64), "99999999999999", "nan"]))
    bad_seed = draw(st.sampled_from(["-1", "x", "1e3", "", str(2**64), str(2**32), "nan"]))
    bad_noise = draw(st.sampled_from(["-0.1", "1.5", "nan", "inf", "x", ""]))
    kind = draw(st.sampled_from(["train-choreographer", "train-behaviours", "collect-activations", "train-vae",
                                 "tsne", "render", "reproduce", "report", "evaluate-behaviours", "expert"]))
    which = draw(st.integers(0, 3))
    s = scratch
    if kind == "train-choreographer":
        args = {"--out": s / name, "--variant": "bbrl", "--episodes": "4", "--eval-every": "2",
                "--eval-episodes": "1"}
        bad = [("--out", bad_out), ("--behaviours", bad_in), ("--episodes", bad_int), ("--variant", name)]
    elif kind == "train-behaviours":
        args = {"--out": s / name, "--episodes": ["2", "2", "2"]}
        bad = [("--out", bad_out), ("--init", bad_in), ("--episodes", [bad_int, "2", "2"]),
               ("--checkpoint-every", bad_int)]
    elif kind == "collect-activations":
        args = {"--out": s / f"{name}.npz", "--episodes": "2"}
        bad = [("--out", bad_out), ("--behaviours", bad_in), ("--episodes", bad_int), ("--noise", bad_noise)]
    elif kind == "train-vae":
        args = {"--data": art / "data.npz", "--out": s / f"{name}.pt", "--epochs": "1"}
        suffix = draw(st.sampled_from([".csv", ".json", ".ckpt", ".FAILED"]))
        bad = [("--out", bad_out), ("--data", bad_in), ("--epochs", bad_int), ("--out", s / f"{name}{suffix}")]
    elif kind == "tsne":
        args = {"--data": art / "data.npz", "--vae": art / "vae.pt", "--out": s / f"{name}.png",
                "--max-points": "50"}
        bad = [("--out", bad_out), ("--data", bad_in), ("--vae", bad_in), ("--max-points", bad_int),
               ("--out", s / f"{name}.jpg"), ("--data", art / "noisy.npz")]
    elif kind == "render":
        args = {"--out": s / f"{name}.gif", "--run": art / "run"}
        bad = [("--out", bad_out), ("--run", bad_in), ("--behaviours", bad_in), ("--episode", bad_seed)]
    elif kind == "reproduce":
        args = {"--preset": "smoke", "--out": s / name}
        bad = [("--out", bad_out), ("--out", art), ("--workers", bad_int), ("--seeds", bad_int),
               ("--preset", name)]
    elif kind == "report":
        args = {"dir": s / name}
        bad = [("dir", bad_in), ("dir", art), ("dir", outside)]
    elif kind == "evaluate-behaviours":
        args = {"--episodes": "1"}
        bad = [("--behaviours", bad_in), ("--episodes", bad_int), ("--noise", bad_noise)]
    else:
        args = {"--episodes": "1"}
        bad = [("--episodes", bad_int), ("--noise", bad_noise), ("--seed", bad_seed)]
    key, value = bad[which % len(bad)]
    args[key] = value
    argv = [kind]
    for k, v in args.items():
        if k == "dir":
            argv.append(str(v))
        else:
            argv += [k, *(map(str, v) if isinstance(v, list) else [str(v)])]
    return argv


@pytest.fixture(scope="module")
def outside(art):
    d = Path(tempfile.mkdtemp(prefix="introspect-outside-"))
    (d / "garbage.bin").write_bytes(os.urandom(300))
    (d / "empty").write_bytes(b"")
    (d / "list.json").write_text("[]\n")
    (d / "keep.txt").write_text("keep\n")
    os.mkfifo(d / "fifo")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_bad_paths_names_values(art, outside, data):
    before_art, before_outside = snapshot(art), snapshot(outside)
    scratch = Path(tempfile.mkdtemp(prefix="introspect-fuzz-"))
    try:
        argv = data.draw(bad_command(art, scratch, outside))
        t = time.time()
        code, err = main(*argv)
        assert code in (1, 2), (argv, code, err)
        one_line(err)
        assert time.time() - t < 20, argv  # refused before any long work
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    assert snapshot(art) == before_art and snapshot(outside) == before_outside
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
