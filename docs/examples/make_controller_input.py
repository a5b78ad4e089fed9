"""Write controller_n1_input.csv: the angles the controller FMU measured in the closed loop.

    python docs/examples/make_controller_input.py [--fmu-dir build/fmu]

Co-simulates the paper case (fjedr_controller_n1 + fjedr_plant_single_link_rig, tuned
preset, 20 s, Ts = 10 ms) and keeps the plant's measured outputs, under the controller
FMU's input names, in the CSV layout ``fmpy simulate --input-file`` reads.  Feeding the
file to the controller FMU alone reproduces the closed loop's commands (one row later:
``fmpy simulate`` reports the outputs of the step that ended at each row's time).
"""
import argparse
from pathlib import Path

from fjedr.fmi.cosim import cosim, default_fmus

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", default=None, help="directory of the built FMUs (default: build/fmu, built if missing)")
    args = ap.parse_args()
    res = cosim(*default_fmus(args.fmu_dir, build=True), stop_time=20.0, step=0.01)
    cols = {"theta[1]": res.columns["theta_meas[1]"], "theta_m[1]": res.columns["theta_m_meas[1]"]}
    with open(HERE / "controller_n1_input.csv", "w") as fh:
        fh.write("time," + ",".join(cols) + "\n")
        for k, t in enumerate(res.time):
            fh.write(f"{float(t)!r}," + ",".join(repr(float(v[k])) for v in cols.values()) + "\n")
    print(HERE / "controller_n1_input.csv")


if __name__ == "__main__":
    main()
