"""From a model name to the margins of the linearised loop, as in a notebook.

    python docs/examples/margins_along_the_run.py

Analyses the tuned preset on the paper's rig (20 s, Ts = 10 ms) at 10 points of the
run and prints, at each, python-control's margins of the loop cut at the plant voltage
(L = -K P), of the sampled loop, and the sampled loop's spectral radius.
The sampled loop's margins come from its frequency response (``method="frd"``): with
18 states it is too large for python-control's default polynomial root finding, whose
coefficients lose the crossings in rounding (gm ~ 1, pm ~ 0 on this stable loop).
"""
import control as ct
import numpy as np

import fjedr

a = fjedr.analyze("single_link_rig", "fat", stop_time=20.0, ts=0.01, points=10)
print(a["verdict"])
print("   t [s]   gm     pm [deg]   gm sampled   pm sampled [deg]   spectral radius")
for t in a.times:
    gm, pm, *_ = ct.stability_margins(a.loop_transfer(t))
    gm_d, pm_d, *_ = ct.stability_margins(a.sampled_loop_transfer(t), method="frd")
    rho = np.abs(ct.poles(a.sampled_loop(t))).max()
    print(f"{t:8.2f} {gm:6.2f} {pm:9.1f} {gm_d:11.2f} {pm_d:16.1f} {rho:18.4f}")
