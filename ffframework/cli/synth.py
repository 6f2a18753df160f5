"""``ffusion synth``: write a synthetic tabletop scene (config ``conf/synth.yaml``)."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from omegaconf import DictConfig

from ffframework.datasets.configs import GeneratorConfig

log = logging.getLogger(__name__)


def generator_config_from(cfg: DictConfig) -> GeneratorConfig:
    """The generator parameters of a composed ``synth`` config (its ``seed`` is the common seed)."""
    from ffframework.datasets.synthetic import as_generator_config

    names = [f.name for f in dataclasses.fields(GeneratorConfig) if f.name != "seed"]
    params = {n: cfg[n] for n in names if n in cfg}
    return as_generator_config(params, seed=int(cfg.seed))


def synth_task(cfg: DictConfig) -> None:
    """Generate the scene of ``cfg`` into ``cfg.out`` or the Hydra run folder; log where."""
    from hydra.core.hydra_config import HydraConfig

    from ffframework.datasets.synthetic import generate_scene, scene_hash

    gcfg = generator_config_from(cfg)
    out = Path(cfg.out) if cfg.get("out") else Path(HydraConfig.get().runtime.output_dir)
    start = time.perf_counter()
    generate_scene(out, gcfg, overwrite=bool(cfg.get("overwrite", False)))
    log.info(
        "wrote %d-frame %dx%d %s scene %s to %s in %.1f s; read it with dataset=synthetic "
        "dataset.path=%s",
        gcfg.frames,
        gcfg.width,
        gcfg.height,
        gcfg.trajectory,
        scene_hash(gcfg),
        out,
        time.perf_counter() - start,
        out,
    )
    print(out)
