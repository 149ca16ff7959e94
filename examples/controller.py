"""A controller of your own
========================

Fingers 1 and 2 explore, the thumb exploits.

A controller (``experiments.loop.Controller``) says only the variance targets it sets per
fingertip (``variance_targets(v_star, n_fingers)``, the thumb last; None for no variance TV)
and whether it takes the repeat bias of paper IV-C. The loop reads nothing else, so a new one
needs no change to it: pass it to ``run_episode``, or register it by name for ``run_sweep``
(a sweep's tasks carry it to their worker processes; define its class in a module or a script
guarded by ``if __name__ == "__main__":``, as here).

    python examples/controller.py [--quick]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from uagrasp.experiments.loop import Controller, Episode, register_controller, run_episode
from uagrasp.experiments.scenes import sample_scene
from uagrasp.experiments.settings import load_settings


@dataclass(frozen=True)
class FingersExplore(Controller):
    """Fingers 1 and 2 explore (V* at their tips), the thumb exploits (0)."""

    def variance_targets(self, v_star: float, n_fingers: int) -> list[float] | None:
        return [v_star] * (n_fingers - 1) + [0.0]


def main(quick: bool = False) -> Episode:
    """Two grasps (quick) or five of the controller on sample 0; returns the episode."""
    mine = register_controller(FingersExplore("fingers", variance="fingers", repeat_bias=True))
    settings = load_settings(None, [f"loop.grasps={2 if quick else 5}"])
    episode = run_episode(settings, sample_scene(settings.scene, 0), mine)
    print("eps after each grasp:", [round(r.eps, 3) for r in episode.records])
    return episode


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two grasps (the tests)")
    main(parser.parse_args().quick)
