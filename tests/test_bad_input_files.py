"""The file backend serves regular files inside its roots only, checked before anything is
opened, with one reason for every refused path; oversized .npy headers are refused unread."""

import os
import threading

import numpy as np
import pytest

from s3.generation.base import GenerationError
from s3.generation.file import MAX_NPY_ELEMENTS, FileBackend


def _clip(frames: int = 40) -> np.ndarray:
    """(T, 22, 3) m Y-up (as HumanML3D .npy files are): a procedural squat, padded or cut."""
    from s3 import humanml3d as hm
    from s3.generation import make_backend
    zup = make_backend("procedural").generate("a person squats", 0).joints
    zup = zup[np.minimum(np.arange(frames), zup.shape[0] - 1)]
    to_zup = hm.yup_to_zup(np.eye(3)[None])[0]  # rows: the Y-up axes in Z-up coordinates
    return zup @ np.linalg.inv(to_zup)


@pytest.fixture()
def dirs(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    np.save(root / "walk.npy", _clip())
    np.save(outside / "secret.npy", _clip())
    return root, outside


def _reason(backend: FileBackend, prompt: str) -> str:
    with pytest.raises(GenerationError) as e:
        backend.generate(prompt, 0)
    return str(e.value)


def test_inside_the_root_is_served(dirs):
    root, _ = dirs
    backend = FileBackend(roots=[root])
    assert backend.generate("walk.npy", 0).num_frames == 40
    assert backend.generate(str(root / "walk.npy"), 0).num_frames == 40
    assert backend.generate(".", 0).num_frames == 40  # the root folder itself


def test_every_refused_path_has_the_same_reason(dirs, tmp_path):
    root, outside = dirs
    backend = FileBackend(roots=[root])
    (root / "escape.npy").symlink_to(outside / "secret.npy")
    prompts = ["/etc/passwd", "/proc/self/environ", "~/.bashrc", str(outside / "secret.npy"),
               str(outside / "missing.npy"), "../outside/secret.npy", "escape.npy",
               "missing.npy", "/no/such/file.npy", "a\x00b.npy"]
    reasons = {p: _reason(backend, p) for p in prompts}
    for prompt, reason in reasons.items():
        # One reason, differing only in the prompt it repeats: existence is not revealed.
        assert reason.replace(repr(prompt.strip()[:200]), "<p>") == \
            reasons["/etc/passwd"].replace("'/etc/passwd'", "<p>"), prompt
        assert "regular files inside" in reason and str(root.resolve()) in reason
        assert "root:" not in reason and "PATH" not in reason  # no file content leaks


def test_no_root_serves_nothing(dirs):
    root, _ = dirs
    for backend in (FileBackend(), FileBackend(roots=[])):
        assert "serves no files" in _reason(backend, str(root / "walk.npy"))


def test_a_fifo_is_refused_without_blocking(dirs):
    root, _ = dirs
    os.mkfifo(root / "x.npy")
    done = []
    worker = threading.Thread(target=lambda: done.append(_reason(FileBackend(roots=[root]),
                                                                   "x.npy")), daemon=True)
    worker.start()
    worker.join(timeout=5.0)
    assert done, "the file backend blocked on a FIFO"
    assert "regular files inside" in done[0]
    # A folder holding a FIFO serves its regular files only.
    assert FileBackend(roots=[root]).generate(".", 1).num_frames == 40


def test_a_huge_npy_header_is_refused_before_loading(dirs):
    root, _ = dirs
    shape = (250_000_000, 22, 3)  # 66 GB of float32 declared in a 128-byte file
    with open(root / "huge.npy", "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f4", "fortran_order": False,
                                                 "shape": shape})
    assert (root / "huge.npy").stat().st_size < 200
    reason = _reason(FileBackend(roots=[root]), "huge.npy")
    assert "header declares an array of shape (250000000, 22, 3)" in reason
    assert "66 GB" in reason and str(MAX_NPY_ELEMENTS) in reason


def test_a_clip_longer_than_a_candidate_may_be_is_refused(dirs):
    root, _ = dirs
    np.save(root / "long.npy", _clip(frames=1300))  # 65 s at 20 fps: its header says so
    assert "60 s of 22 joints at 20 fps" in _reason(FileBackend(roots=[root]), "long.npy")


def test_several_roots(dirs):
    root, outside = dirs
    backend = FileBackend(root=root, roots=[root, outside])
    assert backend.generate(str(outside / "secret.npy"), 0).num_frames == 40
    assert backend.generate("walk.npy", 0).num_frames == 40
