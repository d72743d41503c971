"""Reassemble the release files the GPU run sent back in parts, checking every SHA-256.

Usage: python benchmarks/gpu/join.py FOLDER [--dest DIR]
FOLDER holds ``manifest.json`` and the ``*.partNN`` files ``train_960.py`` wrote under
``$OUT``; each file the manifest lists (``best.pt``, and ``last.pt`` when it differs) is
joined into DIR (default FOLDER), written only when its parts and the whole match the
manifest's sizes and SHA-256. Prints one line per file; exits 1 on the first mismatch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parts import join_parts  # noqa: E402

from kalicalib.errors import KalicalibError  # noqa: E402
from kalicalib.files import load_json  # noqa: E402


def join_folder(folder: Path, dest: Path) -> list[Path]:
    """Every file of ``folder/manifest.json`` joined into ``dest``; returns their paths."""
    manifest = load_json(Path(folder) / "manifest.json", "manifest")
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or not files:
        raise KalicalibError(f"{str(Path(folder) / 'manifest.json')!r}: lists no files")
    Path(dest).mkdir(parents=True, exist_ok=True)
    return [join_parts(folder, entry, Path(dest) / entry["name"]) for entry in files.values()]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--dest", type=Path, default=None)
    args = parser.parse_args()
    try:
        for path in join_folder(args.folder, args.dest or args.folder):
            print(f"{path}: joined, SHA-256 matches the manifest")
    except KalicalibError as exc:
        print(f"join: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
