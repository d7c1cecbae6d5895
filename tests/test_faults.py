"""The fault table (README's reliability section): corrupt and missing files, numbers out of range, two writers,
a full disk mid-checkpoint, a read-only folder. Each gives one line naming what is wrong and exit 2, and leaves
every file as it was (or the previous checkpoint current). The first reliability issue's cases (kills at
every stage, bad arguments) are in ``test_cli.py``, ``test_resume.py`` and ``test_reproduce.py``."""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from jedp.runs.lock import LOCK_NAME, FolderBusy, FolderLock

JEDP = [sys.executable, "-m", "jedp.cli.main"]


def _jedp(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*JEDP, *args], capture_output=True, text=True, timeout=600, cwd=cwd)


def _tree(root: Path) -> dict[str, tuple[int, int] | None]:
    """Every file's size and mtime, and every folder (a writer's lock, taken and given back, touches its
    folder's mtime only)."""
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else None for p in root.rglob("*")}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fault_runs")
    proc = _jedp("train", "--method", "ppo", "--steps", "512", "--n-envs", "1", "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    (run,) = out.iterdir()
    return run


def _rezip(src: Path, dst: Path, member: str, transform) -> None:
    """``src`` with one member's bytes transformed, written to ``dst``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            zout.writestr(name, transform(data) if name == member else data)


def _garbled_weights(policy_pth: bytes) -> bytes:
    """A valid torch archive whose pickled data is not plain tensors (torch's weights-only loader refuses it)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(policy_pth)) as inner, zipfile.ZipFile(buf, "w") as out:
        for name in inner.namelist():
            out.writestr(name, b"\x80\x02cos\nsystem\nq\x00." if name.endswith("data.pkl") else inner.read(name))
    return buf.getvalue()


@pytest.fixture(scope="module")
def faults(trained, tmp_path_factory) -> dict[str, Path]:
    """One folder or file per fault, each a copy of the trained run (or a study folder) with one thing wrong."""
    root = tmp_path_factory.mktemp("faults")

    def copy(name: str) -> Path:
        shutil.copytree(trained, root / name)
        return root / name

    _rezip(trained / "model.zip", copy("weights") / "model.zip", "policy.pth", _garbled_weights)
    _rezip(trained / "model.zip", copy("cut_member") / "model.zip", "policy.pth", lambda b: b[: len(b) // 2])
    (copy("random_bytes") / "model.zip").write_bytes(os.urandom(4096))
    (copy("empty_model") / "model.zip").write_bytes(b"")
    (copy("bad_config") / "config.yaml").write_text("train: [unclosed\n")
    (copy("no_train_section") / "config.yaml").write_text("hyperparams: {}\n")
    blob = (trained / "vecnormalize.pkl").read_bytes()
    (copy("cut_vecnormalize") / "vecnormalize.pkl").write_bytes(blob[: len(blob) // 3])
    resume = copy("bad_pointer")
    (resume / "summary.json").unlink()  # not complete: a resume reads the checkpoint pointer
    (resume / "checkpoints" / "latest.json").write_text("{not json")
    (root / "a_file").write_text("x\n")
    study = root / "study"
    study.mkdir()
    (study / "state.json").write_text('{"settings": {"budget": "smoke"')  # cut mid-write by an old version
    not_object = root / "study_list"
    not_object.mkdir()
    (not_object / "state.json").write_text("[1, 2]\n")
    return {"root": root, "trained": trained, **{p.name: p for p in root.iterdir()}}


#: fault -> (command, text the one line must name). README's fault table lists the same rows.
FAULTS = {
    "model.zip: valid zip, policy weights garbled": (["evaluate", "{weights}"], "model.zip: corrupt model"),
    "model.zip: a member cut short": (["evaluate", "{cut_member}"], "model.zip: truncated or corrupt model"),
    "model.zip: random bytes": (["evaluate", "{random_bytes}"], "model.zip: not a model (not a zip file)"),
    "model.zip: empty": (["evaluate", "{empty_model}"], "model.zip: not a model"),
    "run folder missing": (["evaluate", "{root}/nothing"], "nothing: does not exist"),
    "a file where a run folder is wanted": (["evaluate", "{a_file}"], "a_file: is not a folder"),
    "config.yaml: not YAML": (["evaluate", "{bad_config}"], "config.yaml: corrupt run config, not valid YAML"),
    "config.yaml: no train section": (["evaluate", "{no_train_section}"], "config.yaml: not a run config"),
    "vecnormalize.pkl: truncated": (["evaluate", "{cut_vecnormalize}"], "vecnormalize.pkl: truncated or corrupt"),
    "fine-tune from a corrupt model": (["train", "--finetune", "{weights}", "--method", "ppo"], "corrupt model"),
    "checkpoint pointer: not JSON": (
        ["train", "--resume", "{bad_pointer}"],
        "latest.json: corrupt checkpoint pointer, not valid JSON",
    ),
    "state.json: cut mid-write (status)": (["status", "{study}"], "state.json: corrupt study state, not valid JSON"),
    "state.json: cut mid-write (reproduce)": (["reproduce", "--out", "{study}"], "state.json: corrupt study state"),
    "state.json: not an object": (["status", "{study_list}"], "state.json: not a study state"),
    "--n-envs 0": (["train", "--n-envs", "0", "--steps", "16"], "argument --n-envs: must be >= 1, got 0"),
    "--steps 0": (["evaluate", "{trained}", "--steps", "0"], "argument --steps: must be >= 1, got 0"),
    "--seeds 0": (["reproduce", "--seeds", "0"], "argument --seeds: must be >= 1"),
    "--poisson-ratio 0.7": (["rollout", "--poisson-ratio", "0.7"], "argument --poisson-ratio: must be >= 0, < 0.5"),
    "--delta nan": (["train", "--delta", "nan"], "argument --delta: must be > 0, got nan"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_fault_is_one_line_exit_2_and_changes_nothing(faults, fault):
    args, named = FAULTS[fault]
    args = [a.format(**faults) for a in args]
    before = _tree(faults["root"])
    proc = _jedp(*args, cwd=faults["root"])
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f"jedp {args[0]}: error: "), last
    assert named in last, last
    assert "error: Error" not in last and "weights_only" not in last
    assert _tree(faults["root"]) == before


def test_steps_below_one_rollout_say_what_will_run(tmp_path):
    proc = _jedp("train", "--method", "ppo", "--n-envs", "1", "--steps", "16", "--out", str(tmp_path), "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "--steps 16 is less than one rollout (1 envs x 512 steps): training runs 512 steps" in proc.stdout
    (run,) = tmp_path.iterdir()
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] == 512
    assert "steps: 512" in (run / "config.yaml").read_text()


# ---------------------------------------------------------------------------------------------- one writer
def test_the_lock_refuses_a_second_writer_and_takes_over_a_stale_one(tmp_path, capsys):
    folder = tmp_path / "study"
    with FolderLock(folder):
        record = json.loads((folder / LOCK_NAME).read_text())
        assert record["pid"] == os.getpid() and record["host"]
        with FolderLock(folder):  # re-entrant within one writer
            pass
        assert (folder / LOCK_NAME).exists()
    assert not (folder / LOCK_NAME).exists()
    # A live writer elsewhere (this host, another live pid: the parent of this test process).
    (folder / LOCK_NAME).write_text(json.dumps({"pid": os.getppid(), "host": os.uname().nodename, "started": "t"}))
    with pytest.raises(FolderBusy, match=f"pid {os.getppid()} on"):
        FolderLock(folder).acquire()
    # Another host's lock cannot be checked from here: refused too.
    (folder / LOCK_NAME).write_text(json.dumps({"pid": 1, "host": "elsewhere", "started": "t"}))
    with pytest.raises(FolderBusy, match="elsewhere"):
        FolderLock(folder).acquire()
    # A dead writer's lock on this host is taken over, with a warning.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (folder / LOCK_NAME).write_text(json.dumps({"pid": int(dead.stdout), "host": os.uname().nodename}))
    with FolderLock(folder):
        assert json.loads((folder / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert "taking over a stale lock" in capsys.readouterr().err


def _hold(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock until killed."""
    code = (
        "import sys, time; from jedp.runs.lock import FolderLock; "
        f"FolderLock({str(folder)!r}).acquire(); print('held', flush=True); time.sleep(600)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_of_a_study_or_a_run_exits_2_naming_the_holder(trained, tmp_path):
    study = tmp_path / "study"
    holder = _hold(study)
    try:
        proc = _jedp("reproduce", "--budget", "smoke", "--anatomies", "v0", "--out", str(study))
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert f"another writer holds it, pid {holder.pid} on" in proc.stderr.strip().splitlines()[-1]
        assert not (study / "state.json").exists()
        # A reader never needs the lock.
        assert "holds no study" in _jedp("status", str(study)).stderr
    finally:
        holder.kill()
        holder.wait()
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    (run / "summary.json").unlink()  # an unfinished run, so that --resume would write
    holder = _hold(run)
    try:
        proc = _jedp("train", "--resume", str(run), "--no-progress")
        assert proc.returncode == 2 and f"pid {holder.pid}" in proc.stderr, proc.stderr[-2000:]
    finally:
        holder.kill()
        holder.wait()
    # The holder was SIGKILLed: its lock is stale, and the next writer takes it over.
    proc = _jedp("train", "--resume", str(run), "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "taking over a stale lock" in proc.stderr and not (run / LOCK_NAME).exists()


# ---------------------------------------------------------------------------------------------- full disk
def test_a_full_disk_mid_checkpoint_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    """The second checkpoint fails half-written (ENOSPC while writing its resume state): one OSError naming
    the run, no half checkpoint left, ``latest.json`` still names the first, and a resume finishes the run."""
    from jedp.runs import TrainConfig
    from jedp.train import callbacks, resume_state, train

    cfg = TrainConfig(method="ppo", steps=2048, n_envs=1, out=str(tmp_path), seed=2, checkpoint_every=512)
    real, calls = resume_state.save, []

    def full_disk(model, path):
        calls.append(path)
        if len(calls) == 2:
            Path(path).write_bytes(b"half")
            raise OSError(errno.ENOSPC, "No space left on device")
        real(model, path)

    monkeypatch.setattr(callbacks.resume_state, "save", full_disk)
    with pytest.raises(OSError, match=r"checkpoint at step 1024 not written \(No space left on device\); the previous"):
        train(cfg, progress_bar=False)
    (run,) = tmp_path.iterdir()
    ckpts = run / "checkpoints"
    assert json.loads((ckpts / "latest.json").read_text())["checkpoint"] == "ckpt_0000000512"
    assert sorted(p.name for p in ckpts.iterdir()) == ["ckpt_0000000512", "latest.json"]
    monkeypatch.setattr(callbacks.resume_state, "save", real)
    train(cfg, resume=run, progress_bar=False)
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] == 2048


def test_a_read_only_out_is_one_line(tmp_path, monkeypatch, capsys):
    """``--out`` in a folder that refuses writes (root ignores permission bits, so the refusal is simulated
    where the run folder is made): one line naming the folder, exit 2, nothing written."""
    from jedp.cli.main import main
    from jedp.runs import folder

    def read_only(path, *a, **kw):
        raise PermissionError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(folder.Path, "mkdir", read_only)
    assert main(["train", "--method", "ppo", "--steps", "512", "--n-envs", "1", "--out", str(tmp_path / "ro")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("jedp train: error: ") and "ro" in err[-1] and "read-only file system" in err[-1]
    monkeypatch.undo()
    assert not (tmp_path / "ro").exists()


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temp(tmp_path, monkeypatch):
    from jedp.runs import folder

    path = tmp_path / "state.json"
    folder.write_atomic(path, "old")

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(folder.os, "fsync", no_space)
    with pytest.raises(OSError, match=r"state.json: cannot be written \(No space left on device\)"):
        folder.write_atomic(path, "new")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]
