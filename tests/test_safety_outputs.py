"""What a command writes never replaces what it must not: its own inputs, another artifact's files, a folder,
a device or a FIFO. A write that fails leaves the old file; outputs honour the umask."""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
import time

import pytest
from conftest import ROOT, main, refused, run_cli, snapshot

from introspect.errors import MachineFault, UsageError
from introspect.fileio import atomic_write_bytes, claim_outputs


# ----------------------------------------------------------------------------- tsne --out
def test_tsne_out_naming_its_dataset_is_refused(art, scratch):
    shutil.copy(art / "data.npz", scratch / "D.npz")
    shutil.copy(art / "vae.pt", scratch / "V.pt")
    shutil.copy(art / "vae.json", scratch / "V.json")
    before = snapshot(scratch)
    refused(main("tsne", "--data", scratch / "D.npz", "--vae", scratch / "V.pt", "--out", scratch / "D.npz"),
            2, ".png")
    refused(main("tsne", "--data", scratch / "D.npz", "--vae", scratch / "V.pt", "--out", scratch / "V.png"),
            2, "info file")  # V.png's scores would be V.json, the VAE's own info file
    assert snapshot(scratch) == before


def test_tsne_replaces_only_a_png(art, scratch):
    """A dataset copied to fake.png is not an image: tsne --out fake.png refuses it."""
    shutil.copy(art / "data.npz", scratch / "fake.png")
    before = snapshot(scratch)
    refused(main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", scratch / "fake.png"),
            2, "not a PNG")
    assert snapshot(scratch) == before
    out = scratch / "t.png"  # a previous t-SNE figure is replaced
    assert main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", out, "--max-points", "50")[0] == 0
    assert main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", out, "--max-points", "60")[0] == 0


def test_writer_refuses_what_is_not_a_regular_file(scratch):
    os.mkfifo(scratch / "fifo.png")
    (scratch / "dir.png").mkdir()
    os.symlink(scratch / "elsewhere", scratch / "link.png")
    if ROOT:  # a device node of its own (were the writer wrong, /dev/null would be replaced by a regular file)
        os.mknod(scratch / "null.png", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    before = snapshot(scratch)
    for name in ("fifo.png", "dir.png", "link.png") + (("null.png",) if ROOT else ()):
        with pytest.raises(UsageError, match="not a regular file"):
            atomic_write_bytes(scratch / name, b"png")
        with pytest.raises(UsageError):
            claim_outputs({"figure": scratch / name})
    assert snapshot(scratch) == before


def test_tsne_out_device_or_folder_refused_before_work(art, scratch):
    (scratch / "x.png").mkdir()
    args = ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt"]
    refused(main(*args, "--out", scratch / "x.png"), 2, "folder")
    refused(main(*args, "--out", "/dev/null"), 2)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    (scratch / "y.json").write_text('{"precious": true}\n')  # not a t-SNE result: never replaced
    refused(main(*args, "--out", scratch / "y.png"), 2, "not a t-SNE result")
    assert json.loads((scratch / "y.json").read_text()) == {"precious": True}


# ----------------------------------------------------------------------------- train-vae --out and the files beside it
@pytest.mark.parametrize("name", ["foo.ckpt", "bar.json", "foo.csv", "baz.FAILED"])
def test_train_vae_out_colliding_with_its_own_files_is_refused(art, scratch, name):
    refused(main("train-vae", "--data", art / "data.npz", "--out", scratch / name, "--epochs", "1"), 2,
            "would both be")
    assert list(scratch.iterdir()) == []


def test_train_vae_does_not_replace_files_of_another_artifact(art, scratch):
    (scratch / "results.csv").write_text("a,b\n1,2\n")
    (scratch / "results.json").write_text("{}\n")
    before = snapshot(scratch)
    refused(main("train-vae", "--data", art / "data.npz", "--out", scratch / "results.pt", "--epochs", "1"), 2,
            "belongs to no VAE run")
    assert snapshot(scratch) == before
    refused(main("train-vae", "--data", art / "data.npz", "--out", art / "data.npz", "--epochs", "1"), 2)


# ----------------------------------------------------------------------------- reproduce --out and render --out
def test_reproduce_out_naming_a_file_or_device(scratch):
    (scratch / "f").write_text("keep\n")
    refused(main("reproduce", "--preset", "smoke", "--out", scratch / "f"), 2, "not a folder")
    refused(main("reproduce", "--preset", "smoke", "--out", "/dev/null"), 2, "not a folder")
    assert (scratch / "f").read_text() == "keep\n" and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_render_out_naming_a_folder_refused_before_work(scratch):
    (scratch / "x.gif").mkdir()
    t = time.time()
    refused(main("render", "--out", scratch / "x.gif"), 2, "folder")
    assert time.time() - t < 5


# ----------------------------------------------------------------------------- how a file is written
@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(art, scratch, mask, mode):
    r = run_cli("train-vae", "--data", art / "data.npz", "--out", scratch / "v.pt", "--epochs", "1", "--json",
                preexec_fn=lambda: os.umask(mask))
    assert r.returncode == 0, r.stderr
    for name in ("v.pt", "v.csv", "v.json"):
        assert stat.S_IMODE(os.stat(scratch / name).st_mode) == mode, name


def test_machine_fault_while_writing_leaves_the_old_file(scratch, monkeypatch):
    target = scratch / "f.json"
    target.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(MachineFault, match="No space left"):
        atomic_write_bytes(target, b"new")
    assert target.read_text() == "old\n" and sorted(p.name for p in scratch.iterdir()) == ["f.json"]
