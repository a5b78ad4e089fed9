"""The FAT controller with the eta observer on (tau_eta > 0): the preset the native and FMU tests share."""
from __future__ import annotations

import dataclasses

from fjedr.core.presets import make_controller

OBSERVER = dict(tau_eta=0.03, Tm_hat=(0.08,), tau_lead=0.01, alpha=(25.0,), K_D=(0.22,), Lambda=(4.0,), Q_g=(4.0,),
                tau_v=0.03, tau_md=0.03)
"""Observer, lead and the gains retuned with them, for single_link_rig (docs/derivation.md section 9)."""


def observer_params(plant, ts: float = 0.01):
    """The shipped ``fat`` preset of ``plant`` with :data:`OBSERVER` (per-joint values broadcast), validated."""
    ctrl, _, _ = make_controller("fat", plant, ts)
    p = dataclasses.replace(ctrl.params, **{k: v * plant.n if isinstance(v, tuple) else v for k, v in OBSERVER.items()})
    return p.validate(n=plant.n)
