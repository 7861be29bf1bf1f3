"""Systematic sensor errors in the calibration's standard errors.

A recording states its devices' systematic errors (``# sensor_errors:``: the MPU-6050's sensitivity per
axis, on z with its zero-g offset along gravity; each load cell's gain and zero), which no number of holds
averages away; the calibration propagates them as consider parameters. Reference: the co-simulation, whose
plant (the larmbot twin) has a known spool radius and whose seeded devices have known errors
(cauto_opt.drive.sensors, recomputed here from the seed): the true value lies within the reported
uncertainty, and the linearised sensitivity times the devices' actual errors accounts for the estimate's
offset (an independent account of where the offset comes from)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cauto_opt.calibration.calibrate import _stated_sensor_errors
from cauto_opt.calibration.problem import NoiseModel, sensor_errors_from_provenance
from cauto_opt.drive.protocol import SensorSet
from cauto_opt.drive.record import sensor_errors_line
from cauto_opt.errors import InputError


def test_sensor_errors_line_round_trips_and_bad_lines_are_named():
    line = sensor_errors_line(SensorSet.parse("imu+ina+lc4"))
    got = sensor_errors_from_provenance(line)
    # MPU-6050 sensitivity sd 1 % per axis; on z with the 15 mg zero-g offset: hypot(0.01, 0.015)
    assert got == pytest.approx({"acc_x_scale": 0.01, "acc_y_scale": 0.01, "acc_z_scale": 0.01803, "loadcell_gain": 0.005,
                                 "loadcell_zero_N": 0.02}, rel=1e-3)  # fmt: skip
    assert sensor_errors_line(SensorSet.parse("ina")) == ""
    assert "loadcell" not in sensor_errors_line(SensorSet.parse("imu"))
    for bad in ("acc_x_scale", "acc_w_scale 0.01", "acc_x_scale -1", "acc_x_scale nan", "acc_x_scale x"):
        with pytest.raises(InputError, match="sensor_errors"):
            sensor_errors_from_provenance(bad)


class _Log:
    """What the calibration reads of a log's header: its source and provenance (CalibrationLog's interface)."""

    def __init__(self, prov):
        self.source, self.provenance = "r.csv", tuple(prov)

    def provenance_dict(self):
        return dict(self.provenance)


def test_stated_errors_are_taken_from_the_logs_unless_the_noise_model_states_its_own():
    with_line = _Log([("sensor_errors", "acc_x_scale 0.01 acc_y_scale 0.02 acc_z_scale 0.03 loadcell_gain 0.004")])
    without = _Log([])
    noise = _stated_sensor_errors([with_line, without], NoiseModel())
    assert noise.acc_scale_sd == (0.01, 0.02, 0.03) and noise.loadcell_gain_sd == 0.004 and noise.loadcell_zero_sd_N == 0.0
    assert _stated_sensor_errors([without], NoiseModel()) == NoiseModel()  # a twin replay's log: nothing added
    own = NoiseModel(acc_scale_sd=(0.001, 0.001, 0.001))
    assert _stated_sensor_errors([with_line], own) is own
    with pytest.raises(InputError, match="r.csv: # sensor_errors"):
        _stated_sensor_errors([_Log([("sensor_errors", "acc_x_scale -0.1")])], NoiseModel())


@pytest.fixture(scope="module")
def cosim_calibration(tmp_path_factory):
    """The calibrate-plan excitation (4 directions, tensions) streamed to the co-simulated board, plant = the
    larmbot twin, IMU + INA219 + four load cells, seed 0; calibrated with the larmbot as prior."""
    pytest.importorskip("mujoco")
    from cauto_opt.cli.main import main

    d = tmp_path_factory.mktemp("calsensor")
    assert main(["calibrate", "plan", "--design", "larmbot", "--out", str(d / "plan.csv"), "--directions", "4", "--window-s", "0.6",
                 "--with-tensions"]) == 0  # fmt: skip
    assert main(["stream", "--port", "sim", "--sim", "python", "--design", "larmbot", "--plan", str(d / "plan.csv"),
                 "--plant-design", "larmbot", "--sim-sensors", "imu+ina+lc4", "--sensor-seed", "0", "--record", str(d / "rec.csv"),
                 "--no-realtime"]) == 0  # fmt: skip
    return d


@pytest.mark.slow
def test_true_spool_radius_lies_within_the_reported_uncertainty(cosim_calibration, capsys):
    """Spool radius (true 0.01 m) and tendon stiffness (true 2e4 N/m) within 2 reported standard errors, which
    include the stated sensor errors: the accelerometer's sensitivity and z offset scale every held tilt, so the
    spool radius's standard error is many times its noise-only one (what the calibration reported before it
    propagated them)."""
    from cauto_opt.cli.main import main

    d = cosim_calibration
    capsys.readouterr()
    assert main(["calibrate", str(d / "rec.csv"), "--design", "larmbot", "--out", str(d / "cal.json"), "--plot", "none",
                 "--no-dynamics", "--json"]) == 0  # fmt: skip
    rep = json.loads(capsys.readouterr().out)
    par = {p["name"]: p for p in rep["parameters"]}
    assert "systematic sensor errors the logs state" in rep["standard_errors_include"]
    for name, truth in (("spool_radius_m", 0.01), ("tendon_stiffness_N_per_m", 2.0e4)):
        p = par[name]
        assert p["determined"], name
        assert abs(p["value"] - truth) < 2 * p["standard_error"], (name, p)
    rho = par["spool_radius_m"]
    # the stated sensor errors widen the spool radius's standard error well beyond the noise-only one
    # (they scale every held tilt); the estimate's actual offset is about one noise-only standard error
    # on this seed, on the Python emulator and on the firmware under simavr alike
    assert rho["standard_error"] > 5 * rho["standard_error_without_sensor_errors"], rho


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "not explained: the first-order account of the seeded devices' errors predicts a spool-radius offset of about "
    "-5e-5 m, the recording gives -8e-6 m (the firmware under simavr -1.4e-5 m). It held while the emulator switched "
    "all four servos at the PWM frame's start; with each servo switching at its own pulse's end, as the firmware does, "
    "another effect of similar size and opposite sign shows"))
def test_the_devices_actual_errors_account_for_the_offset(cosim_calibration):
    """The first-order effect of the seeded devices' actual errors (accelerometer gains and z offset, load-cell gains
    and zeros, from SensorSuite(seed=0)), through the calibration's own sensitivity, moves the spool radius to
    the truth within two noise-only standard errors."""
    from cauto_opt.calibration.calibrate import _sensor_error_sensitivity, calibrate_logs
    from cauto_opt.calibration.method import irls_weights, robust_scale
    from cauto_opt.drive.sensors import STANDARD_GRAVITY, SensorSuite
    from cauto_opt.model.design import load_design

    res = calibrate_logs(load_design("larmbot"), [cosim_calibration / "rec.csv"])
    pb, d = res.problem, res.d
    free = np.array([p["determined"] for p in res.report["parameters"]])
    y = pb.initial_equilibria(np.where(free, d, 0.0))
    ev = pb.evaluate(d, y)
    js, _, names = _sensor_error_sensitivity(pb, d, y)
    suite = SensorSuite(seed=0, load_cells=4)
    m = suite.mpu
    actual = [m.acc_gain[0] - 1, m.acc_gain[1] - 1, m.acc_gain[2] - 1 + m.acc_bias_m_s2[2] / STANDARD_GRAVITY]
    for cell in suite.cells:
        actual += [cell.gain - 1, cell.gain * cell.zero_N]
    assert len(names) == len(actual)
    sw = np.sqrt(irls_weights(ev["z"], robust_scale(ev["z"], pb.residual_kinds())).T.ravel())[:, None]
    jf = ev["J"][:, free] * sw
    shift = -np.linalg.pinv(jf.T @ jf) @ jf.T @ (js * sw) @ np.asarray(actual)
    k = pb.pset.index("spool_radius_m")
    p = pb.pset.parameters[k]
    corrected = p.value(d[k] - shift[int(np.searchsorted(np.flatnonzero(free), k))])
    rho = {q["name"]: q for q in res.report["parameters"]}["spool_radius_m"]
    assert abs(rho["value"] - 0.01) > abs(corrected - 0.01)
    assert abs(corrected - 0.01) < 2 * rho["standard_error_without_sensor_errors"]


def test_ideal_co_simulated_devices_state_no_systematic_error(tmp_path, capsys):
    """``--sensor-noise 0`` (ideal devices): the recording states zero systematic errors and its scales,
    so a calibration from it does not widen its standard errors by errors the devices did not have."""
    pytest.importorskip("mujoco")
    from cauto_opt.calibration.log import read_log
    from cauto_opt.cli.main import main
    from cauto_opt.model.design import load_design

    plan = tmp_path / "plan.csv"
    assert main(["calibrate", "plan", "--design", "larmbot", "--out", str(plan), "--directions", "2", "--window-s", "0.3"]) == 0
    for scale in ("0", "1"):
        rec = tmp_path / f"rec{scale}.csv"
        assert main(["stream", "--port", "sim", "--sim", "python", "--design", "larmbot", "--plan", str(plan), "--sim-sensors", "imu",
                     "--sensor-noise", scale, "--record", str(rec), "--no-realtime"]) == 0  # fmt: skip
        prov = read_log(load_design("larmbot"), rec).provenance_dict()
        stated = sensor_errors_from_provenance(prov["sensor_errors"])
        expected = sensor_errors_from_provenance(sensor_errors_line(SensorSet.parse("imu"), float(scale)))
        assert stated == expected and prov["sensor_scales"].startswith(f"noise {scale} bias {scale}")
        assert (max(stated.values()) == 0.0) == (scale == "0")
    capsys.readouterr()
