"""The tiny Kaggle-layout dataset of tests/helpers.py has the layout the readers expect."""

from helpers import write_kaggle_fixture


def test_fixture_has_the_kaggle_layout(tmp_path):
    cameras = write_kaggle_fixture(tmp_path)
    assert len(cameras) == 6
    assert (tmp_path / "basketball-instants-dataset.json").is_file()
    pngs = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.png"))
    assert len(pngs) == 12
    assert "KS-FR-CAEN/24330/camcourt2_1513714964263_40.png" in pngs
    assert (tmp_path / "KS-FR-CAEN/24330/camcourt1_1513714964263.json").is_file()
