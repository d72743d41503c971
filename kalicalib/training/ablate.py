"""``kalicalib ablate``: the paper's Table 1, rerun.

Each row is a config (the full recipe, then ``configs/ablation/*.yaml``, each a delta over
its ``base:``), trained with the same seed on the same frames; the row's figure is the best
validation error on the official metric (cm, the challenge's "MSE"). The table's columns
are read from each config — colour jitter and flip from ``augment``, P.A. sampling from
``grid.sampling``, basket localisation from ``grid.with_rims`` — and a config with an
``ablation_label`` is printed as a labelled row (Nie et al.); the last row is the
challenge baseline's constant camera on the same val frames. ``ablation.md`` is rewritten
after every run, so an interrupted ablation keeps its finished rows; a run that fails is
recorded in its row and the next one starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from ..errors import InputError, KalicalibError
from ..files import quoted, write_text
from ..registration import mean_camera
from .config import CONFIG_DIR, TrainConfig, load_config, read_yaml
from .data import constant_camera_error_cm
from .loop import train

HEADER = ("| Color jittering | Random flip | P.A. sampling | Basket local. | MSE (cm) |\n"
          "|:---:|:---:|:---:|:---:|---:|")


@dataclass
class AblationRow:
    name: str
    config: TrainConfig
    mse_cm: float = math.nan
    error: str = ""
    best_epoch: int | None = None
    fallback: float = math.nan  # share of val images registered by the fallback camera

    def flags(self) -> tuple[bool, bool, bool, bool]:
        aug, grid = self.config.augment, self.config.grid
        return (aug.color_jitter, aug.flip, grid.sampling == "perspective", grid.with_rims)

    def markdown(self) -> str:
        value = f"{self.mse_cm:.2f}" if math.isfinite(self.mse_cm) else (
            f"failed: {self.error}" if self.error else "pending")
        if self.config.ablation_label:
            return f"| {self.config.ablation_label} | | | | {value} |"
        marks = " | ".join("x" if f else " " for f in self.flags())
        return f"| {marks} | {value} |"


PAPER_ORDER = ("no_color_jitter", "no_flip", "uniform_grid", "no_rims", "nie_et_al")


def default_configs() -> list[Path]:
    """The paper's rows in Table 1's order: the bundled ``configs/paper.yaml``, then
    ``configs/ablation/*.yaml`` (the paper's five first, any others after)."""
    paper = CONFIG_DIR / "paper.yaml"
    if not paper.is_file():
        raise InputError(f"{quoted(CONFIG_DIR)}: the bundled configs are missing from this "
                         "install; pass --configs FILE ...")
    order = {name: i for i, name in enumerate(PAPER_ORDER)}
    rows = sorted((CONFIG_DIR / "ablation").glob("*.yaml"),
                  key=lambda p: (order.get(p.stem, len(order)), p.stem))
    return [paper, *rows]


def load_rows(config_paths: Sequence[Path], base: Path | None = None,
              overrides: dict | None = None) -> list[AblationRow]:
    """One row per config; ``base`` replaces the ``base:`` of configs that have one (and is
    the full-recipe row itself when given). ``overrides`` applies to every row."""
    rows, names = [], set()
    for path in config_paths:
        path = Path(path)
        has_base = read_yaml(path).get("base") is not None
        cfg = load_config(path, base if (base and has_base) else None, overrides)
        if base and not has_base:  # the full recipe is the base config itself
            cfg = load_config(base, None, {**(overrides or {}), "name": cfg.name})
        name = cfg.name or path.stem
        if name in names:
            raise InputError(f"{quoted(path)}: two ablation rows are named {name!r}")
        names.add(name)
        rows.append(AblationRow(name, cfg))
    seeds = {row.config.seed for row in rows}
    if len(seeds) > 1:
        raise InputError(f"ablation configs: the rows must share one seed, got {sorted(seeds)}")
    return rows


def markdown_table(rows: Sequence[AblationRow], split: str,
                   baseline_cm: float | None = None) -> str:
    lines = ["# Ablation (KaliCalib Table 1 layout)", "",
             f"Best validation error on the official metric, {split}; same seed for every row.",
             "", HEADER]
    labelled = [r for r in rows if r.config.ablation_label]
    lines += [r.markdown() for r in rows if not r.config.ablation_label]
    lines += [r.markdown() for r in labelled]
    if baseline_cm is not None:
        lines.append(f"| Challenge baseline (constant camera) | | | | {baseline_cm:.2f} |")
    lines += ["", "| row | config name | epochs | input | best epoch | val fallback |",
              "|---|---|---:|---|---:|---:|"]
    lines += [f"| {i + 1} | {r.name} | {r.config.optim.epochs} | "
              f"{r.config.input_size[0]}×{r.config.input_size[1]} | {r.best_epoch or '-'} | "
              + (f"{100 * r.fallback:.0f} % |" if math.isfinite(r.fallback) else "- |")
              for i, r in enumerate(rows)]
    return "\n".join(lines) + "\n"


def run_ablation(rows: Sequence[AblationRow], out_dir, make_sources: Callable,
                 split: str = "val split", progress: bool = True, resume: bool = False) -> Path:
    """Train every row in ``out_dir/<name>/`` and write ``out_dir/ablation.md``.

    ``make_sources(config) -> (train_source, val_source)`` gives each run its frames.
    """
    out_dir = Path(out_dir)
    table = out_dir / "ablation.md"
    for i, row in enumerate(rows):
        if progress:
            print(f"ablation {i + 1}/{len(rows)}: {row.name}", flush=True)
        try:
            train_source, val_source = make_sources(row.config)
            if val_source is None:
                raise InputError("no validation frames: the table needs the val metric")
            result = train(row.config, out_dir / row.name, train_source, val_source,
                           resume=resume, progress=progress)
            row.mse_cm = result.best_val_mse_cm
            scored = [h for h in result.history if "val_mse_cm" in h]
            if scored:
                best = min(scored, key=lambda h: h["val_mse_cm"])
                row.best_epoch, row.fallback = best["epoch"], best["val_fallback"]
        except KalicalibError as exc:
            row.error = str(exc)
        write_text(table, markdown_table(rows, split))
    baseline = _baseline_cm(rows[0].config, make_sources) if rows else None
    write_text(table, markdown_table(rows, split, baseline))
    return table


def _baseline_cm(config: TrainConfig, make_sources: Callable) -> float | None:
    """The challenge baseline's constant camera scored on the same val frames."""
    try:
        _, val_source = make_sources(config)
        if val_source is None:
            return None
        return constant_camera_error_cm(config, val_source, mean_camera(config.input_size))
    except KalicalibError:
        return None
