"""mjx_legs.study.store: chunk files are written atomically."""

import pathlib

import numpy as np
import pytest

from mjx_legs.study import store


def test_atomic_chunk_write(tmp_path):
    path = store.chunk_path(tmp_path / "c", 12, "abc")
    assert path.name == "chunk-00012-abc.npz"
    store.write_chunk(path, {"trial": np.arange(3), "m.x": np.ones(3)}, "abc")
    assert store.read_chunk(path)["m.x"].tolist() == [1, 1, 1]
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary left

    def fail(tmp):
        pathlib.Path(tmp).write_text("partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.atomic_write(tmp_path / "c" / "other.npz", fail)
    assert [p.name for p in path.parent.iterdir()] == [path.name]
