"""Atomic outputs, JSON and image files (kalicalib.files)."""

import os
import stat

import numpy as np
import pytest

from kalicalib.errors import InputError
from kalicalib.files import (atomic_output, load_json, natural_key, read_image, write_image,
                             write_json)


def test_a_failed_write_leaves_neither_output_nor_temporary_file(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"old": 1})
    with pytest.raises(RuntimeError):
        with atomic_output(target) as handle:
            handle.write('{"new": ')
            raise RuntimeError("crash mid-write")
    assert load_json(target) == {"old": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_outputs_get_the_permissions_of_a_plain_open(tmp_path):
    old = os.umask(0o022)
    try:
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
        write_json(tmp_path / "atomic.json", [1])
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "atomic.json").stat().st_mode)
    assert mode == stat.S_IMODE(plain.stat().st_mode) == 0o644


def test_bad_json_and_images_are_one_line_errors_naming_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"bad\.json': not valid JSON"):
        load_json(bad)
    with pytest.raises(InputError, match="not found"):
        load_json(tmp_path / "missing.json")
    fake = tmp_path / "fake.png"
    fake.write_bytes(b"\x89PNG but not really")
    with pytest.raises(InputError, match=r"fake\.png': not a readable image"):
        read_image(fake)


def test_images_round_trip_and_names_sort_naturally(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (12, 20, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", image)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), image)
    assert sorted(["10.png", "2.png", "1.png"], key=natural_key) == ["1.png", "2.png", "10.png"]
