"""A test-only dataset option that injects a fault at one frame (``FFFRAMEWORK_PLUGINS``).

Registered with ``FFFRAMEWORK_PLUGINS=fault_plugins:SPECS`` (this folder on
``PYTHONPATH``): ``dataset=faulty`` is the synthetic scene whose frame ``fail_at``
raises, or sends this process SIGINT / SIGTERM, when it is loaded; ``sleep_s``
slows every frame down so a test can kill the run at a moment of its choosing;
``live=true`` makes it a live source like a camera (Ctrl-C ends its stream).
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass

from ffframework.datasets.configs import SyntheticConfig
from ffframework.plugins.spec import PluginSpec


@dataclass
class FaultyConfig(SyntheticConfig):
    _target_: str = "fault_plugins.FaultyDataset"
    fail_at: int = -1
    action: str = "raise"  # raise | SIGINT | SIGTERM
    sleep_s: float = 0.0
    live: bool = False  # behave like a live camera (Ctrl-C ends the stream)


def _dataset_class():
    from ffframework.datasets.synthetic_dataset import SyntheticDataset

    class FaultyDataset(SyntheticDataset):
        def __init__(self, fail_at=-1, action="raise", sleep_s=0.0, live=False, **kwargs):
            super().__init__(**kwargs)
            self.fail_at, self.action, self.sleep_s = int(fail_at), str(action), float(sleep_s)
            self.live = bool(live)

        def __getitem__(self, i):
            if self.sleep_s > 0:
                time.sleep(self.sleep_s)
            if int(i) == self.fail_at:
                if self.action == "raise":
                    raise RuntimeError(f"injected fault at frame {i}")
                os.kill(os.getpid(), getattr(signal, self.action))
                time.sleep(5)  # the handler raises here
            return super().__getitem__(i)

    return FaultyDataset


def __getattr__(name):  # the implementation is imported only when it is built
    if name == "FaultyDataset":
        return _dataset_class()
    raise AttributeError(name)


SPECS = [PluginSpec("dataset", "faulty", FaultyConfig, "synthetic scene with an injected fault")]
