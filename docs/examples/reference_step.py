"""The closed loop as a python-control system: a 1 mrad reference step at a frozen time of the run.

    python docs/examples/reference_step.py

``fjedr.analyze(...).loop(t)`` is the loop linearised at time t, with the reference
offset ``r[1]`` (rad), the disturbance ``phi[1]`` (V) and the break point input
``d_u[1]`` (V) as inputs.  The step response from r to theta (frozen time, weights
frozen) shows how the tuned loop settles; the in-process run gives the tracking error.
"""
import control as ct
import numpy as np

import fjedr

run = fjedr.simulate("single_link_rig", "fat", stop_time=20.0)
print(f"in-process run: rms |e| over 10-20 s = {run.summary['rms_error'][0]:.4f} rad")

a = fjedr.analyze("single_link_rig", "fat", stop_time=20.0, points=5)
t = a.times[-1]
loop = a.loop(t)
step = ct.step_response(loop, T=np.linspace(0.0, 3.0, 601), input=loop.input_labels.index("r[1]"),
                        output=loop.output_labels.index("theta[1]"))
y = 1e-3 * np.squeeze(step.outputs)                          # 1 mrad step
outside = np.nonzero(np.abs(y - y[-1]) > 0.05 * abs(y[-1]))[0]
t_settle = step.time[outside[-1] + 1] if outside.size else 0.0
print(f"linearised loop at t = {t:g} s: theta after 3 s = {y[-1] * 1e3:.3f} mrad, "
      f"peak {y.max() * 1e3:.3f} mrad, within 5 % of it from t = {t_settle:.2f} s")
