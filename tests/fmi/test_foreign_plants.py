"""Plant FMUs fjedr did not generate, end to end through a port map (fjedr.fmi.portmap, fjedr.fmi.cosim, fjedr.analysis.foreign).

Plants built at test time into tmp (tests/foreign/build.py): a pythonfmu plant with
Modelica-style names, degrees and a normalised command, without state get/set; a plant
written in C against fmpy's FMI 2.0 headers, compiled with gcc, with its own names, an
angle counted from upright the other way round, and state get/set; and the pythonfmu
plant with fjedr's own port names but no fjedr parameter file (connects without a map).  Both encode the
single-link rig (eqs. 1-4), so every result is compared with fjedr's in-process loop on
models/single_link_rig.toml (without the sensor quantisation: these plants output exact
angles).
"""
from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from fmu_fixtures import fmu_dir  # noqa: F401
from foreign.build import build_c_rig, build_modelica_rig, build_own_names_rig

from fjedr.cli import main
from fjedr.core.controller import FatController
from fjedr.fmi.cosim import CosimError, cosim
from fjedr.analysis.foreign import FmuPlant, InProcessPlant, analyze_foreign, perturbed_maps
from fjedr.core.params import MODELS_DIR, load_plant
from fjedr.fmi.portmap import load_port_map
from fjedr.sim.loop import simulate
from fjedr.fmi.ssp import loop_controller_params

TS = 0.01
TOL = 1e-6  # rad, the acceptance bound on the closed loop (measured: 1.5e-10)
MAPS = {"modelica": MODELS_DIR / "maps" / "modelica_rig.toml", "c": MODELS_DIR / "maps" / "c_rig.toml"}
C_NAMES = {"arm_mass": ("rigid", "m"), "arm_com": ("rigid", "lc"), "arm_inertia": ("rigid", "I"),
           "spring_k": ("joint", "K"), "rotor_J": ("joint", "J"), "rotor_B": ("joint", "B"),
           "k_torque": ("joint", "Km"), "k_emf": ("joint", "Kb"), "L_arm": ("joint", "La"), "R_arm": ("joint", "Ra")}
"""The C plant's parameter names -> fjedr's (section, key)."""


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    d = tmp_path_factory.mktemp("foreign")
    return {"modelica": build_modelica_rig(d), "c": build_c_rig(d), "own": build_own_names_rig(d)}


def rig(changes=None):
    """models/single_link_rig.toml without quantisation, with (section, key) -> value changes."""
    p = load_plant("single_link_rig")
    p = dataclasses.replace(p, measurement=dataclasses.replace(p.measurement, quantum=0.0, quantum_m=0.0))
    for (sect, key), value in (changes or {}).items():
        part = getattr(p, sect)
        old = getattr(part, key)
        p = dataclasses.replace(p, **{sect: dataclasses.replace(part, **{key: (value,) if isinstance(old, tuple)
                                                                          else value})})
    return p


def oracle(plant=None, stop_time: float = 20.0):
    return simulate(plant or rig(), FatController(loop_controller_params("single_link_rig"), 1, TS),
                    stop_time=stop_time, ts=TS)


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


# --------------------------------------------------------------------------------------------- the FMUs
@pytest.mark.parametrize("kind", ["modelica", "c"])
def test_foreign_fmus_pass_fmpy_validate(plants, kind):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(plants[kind])) == []


def test_the_two_plants_differ_in_what_matters(plants):
    from fmpy import read_model_description

    m, c = (read_model_description(str(plants[k])) for k in ("modelica", "c"))
    assert not m.coSimulation.canGetAndSetFMUstate and c.coSimulation.canGetAndSetFMUstate
    assert {v.name for v in m.modelVariables if v.causality == "input"} == {"motor.v"}
    assert {v.name for v in c.modelVariables if v.causality == "input"} == {"drive_voltage"}
    assert "fjedr" not in c.generationTool


# --------------------------------------------------------------------------------------------- cosim
@pytest.mark.parametrize("kind", ["modelica", "c"])
def test_cosim_command_line_matches_the_in_process_loop(plants, fmu_dir, kind, tmp_path, capsys):
    rc = main(["cosim", "--controller", str(fmu_dir / "fjedr_controller_n1.fmu"), "--plant", str(plants[kind]),
               "--map", str(MAPS[kind]), "--out", str(tmp_path)])
    assert rc == 0, capsys.readouterr().err
    res, ref = read_csv(tmp_path / "result.csv"), oracle()
    for col in ("theta[1]", "theta_m[1]"):
        d = float(np.max(np.abs(res[col] - ref.columns[col])))
        print(f"{kind}: max |cosim - simulate| {col} = {d:.3g} rad")
        assert d <= TOL
    assert np.max(np.abs(res["u_applied[1]"] - ref.columns["u_applied[1]"])) <= 1e-5
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"] == MAPS[kind].stem and s["u_max"] == [12.0] and s["port_map"] == str(MAPS[kind])
    assert s["rms_error"] == pytest.approx(ref.summary["rms_error"], rel=1e-6)
    assert s["plant_parameters"]["spring.c" if kind == "modelica" else "spring_k"] == 2.0
    assert s["plant_outputs"]["not_in_the_result"] == (["link.phi", "link.w", "motor.phi", "motor.i"]
                                                       if kind == "modelica" else
                                                       ["arm_angle", "arm_rate", "rotor_angle_out", "current"])


def test_jacobi_order_through_a_map_is_simulate_with_delay_1(plants, fmu_dir):
    res = cosim(fmu_dir / "fjedr_controller_n1.fmu", plants["c"], stop_time=5.0, order="jacobi", port_map=MAPS["c"])
    ref = simulate(rig(), FatController(loop_controller_params("single_link_rig"), 1, TS), 5.0, TS, delay=1)
    assert np.max(np.abs(res.columns["theta[1]"] - ref.columns["theta[1]"])) <= TOL


def test_a_plant_with_fjedrs_names_runs_without_map_or_parameter_file(plants, fmu_dir):
    """The issue's first case: it used to stop with "cannot load the plant parameters", then KeyError 'theta[1]'."""
    res = cosim(fmu_dir / "fjedr_controller_n1.fmu", plants["own"], stop_time=5.0)
    ref = oracle(stop_time=5.0)
    assert np.max(np.abs(res.columns["theta[1]"] - ref.columns["theta[1]"])) <= TOL
    s = res.summary
    assert s["plant"] == "OwnNamesRigPlant" and s["u_max"] == [12.0] and s["plant_parameters"]["spring.c"] == 2.0
    assert "no fjedr parameter file" in s["plant_model"]
    assert s["max_abs_error"] == pytest.approx(ref.summary["max_abs_error"], rel=1e-6)


def test_without_a_map_the_error_lists_the_ports_and_a_template(plants, fmu_dir, tmp_path, capsys):
    with pytest.raises(CosimError) as exc:
        cosim(fmu_dir / "fjedr_controller_n1.fmu", plants["modelica"], stop_time=0.1)
    text = str(exc.value)
    assert "no inputs u[i] / outputs theta[i]" in text and "motor.v [1]" in text and "link.phi [deg]" in text
    assert "[[joint]]" in text and "fjedr map-template" in text
    assert main(["cosim", "--controller", str(fmu_dir / "fjedr_controller_n1.fmu"), "--plant",
                 str(plants["modelica"]), "--out", str(tmp_path)]) == 1


def test_map_template_command_gives_a_map_that_runs(plants, fmu_dir, tmp_path, capsys):
    assert main(["map-template", str(plants["c"])]) == 0
    text = capsys.readouterr().out
    assert "drive_voltage [V]" in text and 'command = { input = "drive_voltage", unit = "V" }' in text
    # what a user fills in: the angle is counted from upright, the other way round
    text = text.replace('sign = 1, offset = 0.0', 'sign = -1, offset = 3.141592653589793')
    (tmp_path / "map.toml").write_text(text)
    res = cosim(fmu_dir / "fjedr_controller_n1.fmu", plants["c"], stop_time=2.0, port_map=tmp_path / "map.toml")
    ref = oracle(stop_time=2.0)
    assert np.max(np.abs(res.columns["theta[1]"] - ref.columns["theta[1]"])) <= TOL


def test_bad_map_exits_2_with_one_line(plants, fmu_dir, tmp_path, capsys):
    bad = MAPS["modelica"].read_text().replace('theta = { output = "link.phi", unit = "deg" }',
                                               'theta = { output = "link.phi", unit = "rad" }')
    (tmp_path / "bad.toml").write_text(bad)
    rc = main(["cosim", "--controller", str(fmu_dir / "fjedr_controller_n1.fmu"), "--plant", str(plants["modelica"]),
               "--map", str(tmp_path / "bad.toml"), "--stop-time", "0.1", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "bad.toml: joint[1].theta.unit = 'rad': the FMU declares unit 'deg' for link.phi" in err


def test_normalised_full_scale_below_the_controller_limit_is_refused(plants, fmu_dir):
    pm = load_port_map(MAPS["modelica"])
    j = pm.joints[0]
    low = dataclasses.replace(pm, joints=(dataclasses.replace(j, command=dataclasses.replace(j.command,
                                                                                          full_scale=10.0)),))
    with pytest.raises(CosimError, match=r"full_scale = 10.0 V is below the controller's u_max\[1\] = 12.0 V"):
        cosim(fmu_dir / "fjedr_controller_n1.fmu", plants["modelica"], stop_time=0.1, port_map=low)


# --------------------------------------------------------------------------------------------- analysis
def _frozen_reference():
    from fjedr.analysis import analyze

    return analyze(rig(), FatController(loop_controller_params("single_link_rig"), 1, TS), points=10, bode_points=0)


@pytest.fixture(scope="module")
def frozen():
    return _frozen_reference()


@pytest.mark.parametrize("kind, npts", [("c", 5), ("modelica", 2)])
def test_analysis_agrees_with_the_in_process_analysis(plants, frozen, kind, npts):
    """Same method on fjedr's plant: <= 1e-6 (finite differences of two integrators that agree to 1e-9);
    fjedr.analysis.analyze (frozen point of the known equations): <= 1e-3 on the spectral radius, the
    change of the linearisation over the 13-sample pulse window (measured <= 1.7e-4 on this run)."""
    ks = [p["k"] for p in frozen["points"] if p["k"] <= 1987][:npts]
    with FmuPlant(plants[kind], MAPS[kind]) as fp:
        a = analyze_foreign(fp, points=ks)
    b = analyze_foreign(InProcessPlant(rig()), points=ks)
    assert a["method"] == ("state" if kind == "c" else "re-simulation")
    ref = {p["k"]: p for p in frozen["points"]}
    for p, q in zip(a["points"], b["points"]):
        assert not p["saturated"] and p["order"] == 5
        r = ref[p["k"]]
        print(f"{kind} k={p['k']}: rho {p['spectral_radius']:.6f} (in-process same method {q['spectral_radius']:.6f}, "
              f"frozen {r['spectral_radius']:.6f}), pm {p['pm']:.2f} deg (frozen {r['pm_sampled']:.2f})")
        assert abs(p["spectral_radius"] - q["spectral_radius"]) <= 1e-6
        assert abs(p["pm"] - q["pm"]) <= 1e-3
        assert abs(p["spectral_radius"] - r["spectral_radius"]) <= 1e-3
        assert abs(p["pm"] - r["pm_sampled"]) <= 3.0
    assert a["verdict"].startswith("sampled loop stable")


@pytest.mark.parametrize("kind", ["c", "modelica"])
def test_analyze_command_line_states_how_the_plant_was_linearised(plants, kind, tmp_path, capsys):
    rc = main(["analyze", "--plant-fmu", str(plants[kind]), "--map", str(MAPS[kind]), "--points", "2",
               "--stop-time", "4", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    a = json.loads((tmp_path / "analysis.json").read_text())
    how = "through the FMU's own state" if kind == "c" else "by re-simulation from the start"
    assert how in a["plant_linearisation"] and how in out
    assert len(a["points"]) == 2 and a["worst"]["spectral_radius"] < 1


def test_analyze_without_a_map_reports_the_ports(plants, tmp_path, capsys):
    assert main(["analyze", "--plant-fmu", str(plants["modelica"]), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("fjedr analyze: error: plant FMU ModelicaRigPlant.fmu") and "motor.v [1]" in err


# --------------------------------------------------------------------------------------------- campaign
def test_perturbed_maps_vary_the_real_parameters_only():
    pm = load_port_map(MAPS["c"]).with_parameters({"substeps": 50})
    cases = perturbed_maps(pm, 2, 0.2, seed=3)
    assert [c[0] for c in cases] == ["nominal", "perturbed_3", "perturbed_4"]
    for _, m, values in cases[1:]:
        assert set(values) == set(C_NAMES) and m.parameters["substeps"] == 50
        assert all(0.8 <= values[k] / pm.parameters[k] <= 1.2 for k in values)
    assert cases[1][2] == perturbed_maps(pm, 1, 0.2, seed=3)[1][2]  # seeded


def _check_campaign(out_dir, stop_time):
    records = json.loads((out_dir / "campaign.json").read_text())["records"]
    assert [r["status"] for r in records] == ["ok"] * len(records)
    for r in records:
        plant = rig({C_NAMES[k]: v for k, v in r["parameters"].items()})
        ref = oracle(plant, stop_time).summary
        assert r["summary"]["max_abs_error"] == pytest.approx(ref["max_abs_error"], rel=1e-6, abs=1e-9)
    return records


def test_campaign_command_line_on_the_c_plant_matches_in_process_runs(plants, fmu_dir, tmp_path, capsys):
    main(["campaign", "--plant-fmu", str(plants["c"]), "--map", str(MAPS["c"]), "--controller-fmu",
          str(fmu_dir / "fjedr_controller_n1.fmu"), "--samples", "2", "--stop-time", "2", "--out", str(tmp_path)])
    records = _check_campaign(tmp_path, 2.0)
    assert len(records) == 3 and records[1]["parameters"] != records[2]["parameters"]
    assert (tmp_path / "campaign.csv").exists()


@pytest.mark.slow
def test_campaign_command_line_on_the_pythonfmu_plant(plants, fmu_dir, tmp_path):
    """The pythonfmu plant in dask worker processes; its parameters differ in name, so only the nominal
    run is compared with the in-process loop here (the perturbed ones: finite and recorded)."""
    main(["campaign", "--plant-fmu", str(plants["modelica"]), "--map", str(MAPS["modelica"]), "--controller-fmu",
          str(fmu_dir / "fjedr_controller_n1.fmu"), "--samples", "4", "--stop-time", "2", "--out", str(tmp_path)])
    records = json.loads((tmp_path / "campaign.json").read_text())["records"]
    assert [r["status"] for r in records] == ["ok"] * 5
    assert records[0]["summary"]["max_abs_error"] == pytest.approx(oracle(stop_time=2.0).summary["max_abs_error"],
                                                                   rel=1e-6)


# --------------------------------------------------------------------------------------------- tune
def test_tune_evaluates_a_candidate_on_the_fmu_as_on_the_model(plants):
    from fjedr.analysis.foreign import ForeignPlant
    from fjedr.core.params import load_toml
    from fjedr.tuning import Case, run_case

    table = load_toml(MODELS_DIR / "single_link_rig.fat.toml")
    fp = ForeignPlant.load(plants["c"], MAPS["c"], like=rig())
    cost_fmu, s_fmu = run_case(table, Case("nominal", fp), stop_time=4.0)
    cost_ref, s_ref = run_case(table, Case("nominal", rig()), stop_time=4.0)
    assert cost_fmu == pytest.approx(cost_ref, rel=1e-6)
    assert s_fmu["max_abs_error"] == pytest.approx(s_ref["max_abs_error"], rel=1e-6)


def test_tune_command_line_on_a_plant_fmu(plants, tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    rc = main(["tune", "--plant-fmu", str(plants["c"]), "--map", str(MAPS["c"]), "--robust", "1", "--max-evals", "2",
               "--stop-time", "2", "--analyze-points", "2", "--out", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "FAT preset for c_rig" in text and "--plant-fmu" in text and "black-box FMU analysis" in text
    assert "Start vs written" in text
    from fjedr.core.fat_params import load_controller
    from fjedr.core.params import load_toml

    load_controller(load_toml(out), 1, r=1.0, u_max=12.0, file=out)  # a valid preset
    capsys.readouterr()
    assert main(["tune", "--plant-fmu", str(plants["c"]), "--map", str(MAPS["c"]), "--margin", "1", "--out",
                 str(out)]) == 2
    assert "a plant FMU is a black box" in capsys.readouterr().err
