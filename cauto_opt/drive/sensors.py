"""Register-level models of the sensing board's devices, and the servo power model that feeds the monitor.

Shared by the Python emulator of the board (:mod:`cauto_opt.drive.emulator`) and the simavr
co-simulation (:mod:`cauto_opt.cosim`): each device is fed physical values and answers the
registers the firmware reads, with seeded noise and bias of datasheet magnitudes.

Devices
-------
:class:`MPU6050` (I2C 0x68)
    ``WHO_AM_I`` (0x75) reads 0x68; ``PWR_MGMT_1`` (0x6B) resets to 0x40 (asleep: the data
    registers read 0 until the firmware writes 0); ``GYRO_CONFIG`` (0x1B) and ``ACCEL_CONFIG``
    (0x1C) select the full scale (bits 4..3: +-250 .. +-2000 deg/s, +-2 .. +-16 g); data registers
    ``ACCEL_XOUT_H`` 0x3B .. 0x40, ``TEMP_OUT_H`` 0x41..0x42, ``GYRO_XOUT_H`` 0x43 .. 0x48, big-endian
    signed 16-bit, saturating; a burst read auto-increments the register address. Input: specific
    force (reads +g up at rest) [m/s^2] and angular velocity [rad/s] in the IMU frame.
    Noise and bias (MPU-6000/6050 product specification rev. 3.4, table 6.1/6.2):
    accelerometer noise density 400 ug/sqrt(Hz), gyro rate noise density 0.005 deg/s/sqrt(Hz),
    both white over the filter bandwidth ``bandwidth_Hz`` (default 44 Hz: the DLPF setting 3 the
    firmware programs, :data:`cauto_opt.drive.protocol.MPU6050_INIT`); gyro zero-rate offset drawn once per device, normal with sd
    :data:`GYRO_BIAS_SD_DPS` (the datasheet's +-20 deg/s is the tolerance, about 3 sd); accelerometer
    zero-g offset normal with sd :data:`ACC_BIAS_SD_G` per axis (the datasheet tolerance +-50 mg
    x/y, +-80 mg z is that of an untrimmed part; 15 mg is what a part keeps after the usual
    one-point trim); sensitivity error normal, sd 1 % (datasheet +-3 % tolerance).
:class:`INA219` (I2C 0x40)
    Registers 0x00 configuration (reset 0x399F: 32 V bus range, PGA /8 = +-320 mV shunt range),
    0x01 shunt voltage (signed, 10 uV LSB), 0x02 bus voltage (bits 15..3, 4 mV LSB; bit 1 CNVR,
    bit 0 OVF), 0x03 power, 0x04 current (signed), 0x05 calibration (0 at reset: current and power
    read 0). ``current = shunt * calibration / 4096`` and ``power = current * bus / 5000`` in
    register counts (datasheet section 8.5), so ``power_LSB = 20 current_LSB``. Input: the bus
    voltage at the load [V] and the current through the shunt [A]. Shunt :data:`SHUNT_OHM` (the
    common breakout's R100). Errors (INA219 datasheet, table 7.5): shunt offset normal sd 10 uV
    (typical +-10 uV), gain error normal sd 0.2 % (typical), bus voltage gain error sd 0.2 %,
    conversion noise 1 LSB rms on each.
:class:`HX711` (per tendon, DOUT/PD_SCK)
    24-bit two's complement, channel A gain 128 (25 clock pulses per read). Input: the tension [N].
    A load cell of 1 mV/V at 5 V excitation and :data:`LOADCELL_RATED_N` capacity gives 5 mV at
    rated load (the firmware's default scale :data:`cauto_opt.drive.protocol.LOADCELL_N_PER_COUNT`:
    a 5 kg bar cell of 1 mV/V); the gain-128 input range is +-20 mV = +-2^23 counts. Noise 90 nV rms
    at 80 SPS (HX711 datasheet), i.e. about 38 counts; the residual zero after taring normal sd
    :data:`LOADCELL_ZERO_SD_N`; sensitivity error sd 0.5 % (a calibrated cell's tolerance).

All draws come from one :class:`numpy.random.SeedSequence` per board (``seed``), one child
stream per device, so the same seed gives the same bias and the same noise sequence whatever the
order the devices are read in.

Servo power model (:class:`ServoPowerModel`)
--------------------------------------------
Each hobby servo is a permanent-magnet DC motor behind its gear, written at the output shaft: torque
``tau_i = F_i rho`` (tendon tension times spool radius), shaft speed ``omega_i`` (positive when
winding against the tension). The motor current is ``I_m = |tau| / K_T`` (output-referred torque
constant), the bridge draws the winding's copper loss plus the mechanical power it delivers,
``P_i = R I_m^2 + max(tau omega, 0)`` (no regeneration into the bus), plus the electronics'
quiescent current ``I_q``. Constants of an MG996R-class servo at 6 V: stall torque 1.1 N m at
stall current 2.5 A, so ``K_T = 0.44 N m/A`` and ``R = 6 V / 2.5 A = 2.4 ohm``, ``I_q = 10 mA``.
The bus: a ``V_s = 6 V`` supply with ``R_s = 0.05 ohm`` source and wiring resistance, so the bus
current is ``I = n I_q + sum_i P_i / V`` with ``V = V_s - R_s I`` (solved by fixed point), and the
monitor sees that current and voltage. The paper's power plot (its Fig. 12) is the monitor's power
register, i.e. this ``V I`` as the INA219 measures it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cauto_opt.drive import protocol as proto
from cauto_opt.errors import InputError

__all__ = [
    "ACC_BIAS_SD_G",
    "GYRO_BIAS_SD_DPS",
    "HX711",
    "INA219",
    "LOADCELL_RATED_N",
    "LOADCELL_ZERO_SD_N",
    "MPU6050",
    "PlantState",
    "SHUNT_OHM",
    "SensorSuite",
    "ServoPowerModel",
    "STANDARD_GRAVITY",
]

STANDARD_GRAVITY = proto.STANDARD_GRAVITY
# --- MPU-6050
ACC_NOISE_DENSITY_G = 400e-6  # g/sqrt(Hz)
GYRO_NOISE_DENSITY_DPS = 0.005  # deg/s/sqrt(Hz)
GYRO_BIAS_SD_DPS = 20.0 / 3.0
ACC_BIAS_SD_G = 0.015
IMU_SENSITIVITY_SD = 0.01
# --- INA219
SHUNT_OHM = proto.INA219_SHUNT_OHM
SHUNT_LSB_V = 10e-6
BUS_LSB_V = 4e-3
SHUNT_OFFSET_SD_V = 10e-6
INA_GAIN_SD = 0.002
# --- HX711 + load cell
LOADCELL_RATED_N = 5.0 * STANDARD_GRAVITY  # a 5 kg bar cell
LOADCELL_FULL_SCALE_V = 0.020  # gain 128 at AVDD 5 V: +-0.5 AVDD / 128 ~ 20 mV
LOADCELL_OUTPUT_V = 0.005  # 1 mV/V at 5 V excitation, at rated load
HX711_NOISE_V = 90e-9
LOADCELL_ZERO_SD_N = 0.02
LOADCELL_GAIN_SD = 0.005


def _int16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


@dataclass(frozen=True)
class PlantState:
    """The physical values the devices read at one instant.

    Attributes
    ----------
    time_s : float
        Simulated time [s].
    specific_force_m_s2 : tuple of float, shape (3,)
        Accelerometer input in the IMU frame (+g up at rest) [m/s^2].
    angular_velocity_rad_s : tuple of float, shape (3,)
        Gyro input in the IMU frame [rad/s].
    tensions_N : tuple of float, shape (n,)
        Tendon tensions [N].
    servo_torques_Nm : tuple of float, shape (n,)
        Output-shaft torque of each servo (tension times spool radius) [N m].
    servo_speeds_rad_s : tuple of float, shape (n,)
        Shaft speed, positive winding against the tension [rad/s].
    """

    time_s: float
    specific_force_m_s2: tuple[float, float, float]
    angular_velocity_rad_s: tuple[float, float, float]
    tensions_N: tuple[float, ...] = ()
    servo_torques_Nm: tuple[float, ...] = ()
    servo_speeds_rad_s: tuple[float, ...] = ()

    @classmethod
    def at_rest(cls, n: int = 0) -> PlantState:
        """Upright and still: +g on z, nothing moving."""
        return cls(0.0, (0.0, 0.0, STANDARD_GRAVITY), (0.0, 0.0, 0.0), (0.0,) * n, (0.0,) * n, (0.0,) * n)


# ------------------------------------------------------------------------------------------ MPU-6050
class MPU6050:
    """MPU-6050 accelerometer and gyro (see the module docstring)."""

    ADDRESS = 0x68
    SMPLRT_DIV = 0x19
    CONFIG = 0x1A
    GYRO_CONFIG = 0x1B
    ACCEL_CONFIG = 0x1C
    ACCEL_XOUT_H = 0x3B
    TEMP_OUT_H = 0x41
    GYRO_XOUT_H = 0x43
    PWR_MGMT_1 = 0x6B
    WHO_AM_I = 0x75
    WHO_AM_I_VALUE = 0x68

    def __init__(self, rng: np.random.Generator, bandwidth_Hz: float = 44.0, noise_scale: float = 1.0,
                 bias_scale: float = 1.0, temperature_C: float = 25.0) -> None:  # fmt: skip
        self.rng = rng
        self.regs = bytearray(0x80)
        self.regs[self.PWR_MGMT_1] = 0x40
        self.regs[self.WHO_AM_I] = self.WHO_AM_I_VALUE
        self.temperature_C = temperature_C
        self.acc_noise_m_s2 = noise_scale * ACC_NOISE_DENSITY_G * STANDARD_GRAVITY * math.sqrt(bandwidth_Hz)
        self.gyro_noise_rad_s = noise_scale * math.radians(GYRO_NOISE_DENSITY_DPS) * math.sqrt(bandwidth_Hz)
        self.acc_bias_m_s2 = bias_scale * rng.normal(0.0, ACC_BIAS_SD_G * STANDARD_GRAVITY, 3)
        self.gyro_bias_rad_s = bias_scale * rng.normal(0.0, math.radians(GYRO_BIAS_SD_DPS), 3)
        self.acc_gain = 1.0 + bias_scale * rng.normal(0.0, IMU_SENSITIVITY_SD, 3)
        self.gyro_gain = 1.0 + bias_scale * rng.normal(0.0, IMU_SENSITIVITY_SD, 3)

    @property
    def awake(self) -> bool:
        return not self.regs[self.PWR_MGMT_1] & 0x40

    @property
    def acc_lsb_per_g(self) -> float:
        return 16384.0 / (1 << ((self.regs[self.ACCEL_CONFIG] >> 3) & 3))

    @property
    def gyro_lsb_per_dps(self) -> float:
        return 131.0 / (1 << ((self.regs[self.GYRO_CONFIG] >> 3) & 3))

    def update(self, specific_force_m_s2: Sequence[float], angular_velocity_rad_s: Sequence[float]) -> None:
        """New physical values: the data registers get one noisy conversion (zeros while asleep)."""
        acc = self.acc_gain * np.asarray(specific_force_m_s2, float) + self.acc_bias_m_s2 + self.rng.normal(0.0, self.acc_noise_m_s2, 3)
        gyr = self.gyro_gain * np.asarray(angular_velocity_rad_s, float) + self.gyro_bias_rad_s + self.rng.normal(0.0, self.gyro_noise_rad_s, 3)
        if not self.awake:
            return
        a = [_int16(v / STANDARD_GRAVITY * self.acc_lsb_per_g) for v in acc]
        g = [_int16(math.degrees(v) * self.gyro_lsb_per_dps) for v in gyr]
        temp = _int16((self.temperature_C - 36.53) * 340.0)
        for i, v in enumerate([*a, temp, *g]):
            self.regs[self.ACCEL_XOUT_H + 2 * i : self.ACCEL_XOUT_H + 2 * i + 2] = (v & 0xFFFF).to_bytes(2, "big")

    def write(self, reg: int, data: bytes) -> None:
        """An I2C write: the register pointer then data bytes (auto-increment)."""
        for i, b in enumerate(data):
            r = (reg + i) & 0x7F
            if r == self.WHO_AM_I:
                continue  # read-only
            if r == self.PWR_MGMT_1 and b & 0x80:  # DEVICE_RESET
                self.regs[:] = bytearray(0x80)
                self.regs[self.PWR_MGMT_1] = 0x40
                self.regs[self.WHO_AM_I] = self.WHO_AM_I_VALUE
                continue
            self.regs[r] = b

    def read(self, reg: int, count: int = 1) -> bytes:
        """An I2C read of ``count`` bytes from ``reg`` on (auto-increment)."""
        return bytes(self.regs[(reg + i) & 0x7F] for i in range(count))

    def raw(self) -> tuple[int, int, int, int, int, int]:
        """(ax, ay, az, gx, gy, gz) as the firmware reads them (a 14-byte burst from ACCEL_XOUT_H)."""
        b = self.read(self.ACCEL_XOUT_H, 14)
        v = [int.from_bytes(b[i : i + 2], "big", signed=True) for i in range(0, 14, 2)]
        return v[0], v[1], v[2], v[4], v[5], v[6]


# ------------------------------------------------------------------------------------------ INA219
class INA219:
    """INA219 bus voltage / current / power monitor (see the module docstring)."""

    ADDRESS = 0x40
    CONFIG, SHUNT, BUS, POWER, CURRENT, CALIBRATION = range(6)
    CONFIG_RESET = 0x399F

    def __init__(self, rng: np.random.Generator, shunt_ohm: float = SHUNT_OHM, noise_scale: float = 1.0, bias_scale: float = 1.0) -> None:
        self.rng = rng
        self.shunt_ohm = shunt_ohm
        self.regs = [self.CONFIG_RESET, 0, 0, 0, 0, 0]
        self.noise_scale = noise_scale
        self.shunt_offset_V = bias_scale * rng.normal(0.0, SHUNT_OFFSET_SD_V)
        self.shunt_gain = 1.0 + bias_scale * rng.normal(0.0, INA_GAIN_SD)
        self.bus_gain = 1.0 + bias_scale * rng.normal(0.0, INA_GAIN_SD)

    def _shunt_range_V(self) -> float:
        pga = (self.regs[self.CONFIG] >> 11) & 3
        return 0.040 * (1 << pga)

    def update(self, bus_V: float, current_A: float) -> None:
        """New physical values: one conversion of shunt and bus voltage; current and power follow."""
        vs = self.shunt_gain * current_A * self.shunt_ohm + self.shunt_offset_V + self.noise_scale * self.rng.normal(0.0, SHUNT_LSB_V)
        vb = self.bus_gain * bus_V + self.noise_scale * self.rng.normal(0.0, BUS_LSB_V)
        rng_v = self._shunt_range_V()
        vs = max(-rng_v, min(rng_v, vs))
        shunt = _int16(vs / SHUNT_LSB_V)
        bus_range = 32.0 if self.regs[self.CONFIG] & 0x2000 else 16.0
        ovf = vb > bus_range or abs(vs) >= rng_v
        bus = max(0, min(8191, round(vb / BUS_LSB_V)))
        self.regs[self.SHUNT] = shunt & 0xFFFF
        self.regs[self.BUS] = (bus << 3) | 0x2 | int(ovf)
        cal = self.regs[self.CALIBRATION]
        cur = _int16(math.trunc(shunt * cal / 4096))
        self.regs[self.CURRENT] = cur & 0xFFFF
        self.regs[self.POWER] = max(0, min(0xFFFF, math.trunc(abs(cur) * bus / 5000)))

    def write(self, reg: int, value: int) -> None:
        """A 16-bit register write (configuration, calibration; bit 15 of the configuration resets)."""
        if reg == self.CONFIG:
            if value & 0x8000:
                self.regs = [self.CONFIG_RESET, 0, 0, 0, 0, 0]
                return
            self.regs[self.CONFIG] = value & 0x7FFF
        elif reg == self.CALIBRATION:
            self.regs[self.CALIBRATION] = value & 0xFFFE  # bit 0 is void
        # other registers are read-only

    def read(self, reg: int) -> bytes:
        """A 16-bit register read, big-endian (reading the power register clears CNVR)."""
        if not 0 <= reg <= 5:
            return b"\x00\x00"
        v = self.regs[reg]
        if reg == self.POWER:
            self.regs[self.BUS] &= ~0x2
        return v.to_bytes(2, "big")

    @staticmethod
    def calibration_for(current_lsb_A: float, shunt_ohm: float = SHUNT_OHM) -> int:
        """The calibration register value for ``current_lsb_A`` (datasheet equation 1)."""
        return int(math.trunc(0.04096 / (current_lsb_A * shunt_ohm))) & 0xFFFE


# ------------------------------------------------------------------------------------------ HX711
class HX711:
    """HX711 24-bit ADC with a load cell on channel A, gain 128 (see the module docstring)."""

    GAIN_128_PULSES = 25

    def __init__(self, rng: np.random.Generator, noise_scale: float = 1.0, bias_scale: float = 1.0) -> None:
        self.rng = rng
        self.noise_scale = noise_scale
        self.zero_N = bias_scale * rng.normal(0.0, LOADCELL_ZERO_SD_N)
        self.gain = 1.0 + bias_scale * rng.normal(0.0, LOADCELL_GAIN_SD)
        self.count = 0
        self.ready = False  # DOUT low: a conversion waits

    @staticmethod
    def counts_per_N() -> float:
        """Nominal counts per newton of the cell (1 mV/V, 5 V, rated :data:`LOADCELL_RATED_N`): the
        inverse of the firmware's default scale."""
        return LOADCELL_OUTPUT_V / LOADCELL_RATED_N / LOADCELL_FULL_SCALE_V * (1 << 23)

    def update(self, tension_N: float) -> None:
        """One conversion of the cell's output."""
        noise = self.noise_scale * self.rng.normal(0.0, HX711_NOISE_V / LOADCELL_FULL_SCALE_V * (1 << 23))
        c = round(self.gain * (tension_N + self.zero_N) * self.counts_per_N() + noise)
        self.count = max(-(1 << 23), min((1 << 23) - 1, c))
        self.ready = True

    def shift_out(self, pulses: int = GAIN_128_PULSES) -> list[int]:
        """DOUT at each PD_SCK pulse: the 24 bits MSB first, then high for the gain pulses; DOUT goes high."""
        word = self.count & 0xFFFFFF
        bits = [(word >> (23 - i)) & 1 for i in range(24)] + [1] * max(0, pulses - 24)
        self.ready = False
        return bits[:pulses]

    def raw(self) -> int:
        """The signed 24-bit count the firmware assembles from :meth:`shift_out`."""
        w = 0
        for b in self.shift_out()[:24]:
            w = (w << 1) | b
        return w - (1 << 24) if w & 0x800000 else w


# ------------------------------------------------------------------------------------------ power
@dataclass(frozen=True)
class ServoPowerModel:
    """The servo bus's electrical model (module docstring: constants and equations)."""

    supply_V: float = 6.0
    source_resistance_ohm: float = 0.05
    quiescent_A: float = 0.010
    torque_constant_Nm_per_A: float = 0.44
    winding_resistance_ohm: float = 2.4

    def __post_init__(self) -> None:
        for name in ("supply_V", "torque_constant_Nm_per_A"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(name, v, "a positive number")
        for name in ("source_resistance_ohm", "quiescent_A", "winding_resistance_ohm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(name, v, "a number >= 0")

    def servo_power_W(self, torques_Nm: Sequence[float], speeds_rad_s: Sequence[float]) -> np.ndarray:
        """Electrical power each servo's bridge draws besides its quiescent current [W], (n,)."""
        tau = np.asarray(torques_Nm, float)
        w = np.asarray(speeds_rad_s, float)
        i_m = np.abs(tau) / self.torque_constant_Nm_per_A
        return self.winding_resistance_ohm * i_m**2 + np.maximum(tau * w, 0.0)

    def bus(self, torques_Nm: Sequence[float], speeds_rad_s: Sequence[float]) -> tuple[float, float, float]:
        """(bus voltage [V], bus current [A], power V I [W]) at the monitor."""
        n = len(torques_Nm)
        p = float(np.sum(self.servo_power_W(torques_Nm, speeds_rad_s)))
        v = self.supply_V
        current = n * self.quiescent_A
        for _ in range(20):  # V = Vs - Rs I, I = n Iq + P / V: a contraction for any sane load
            current = n * self.quiescent_A + p / max(v, 1e-3)
            v_new = self.supply_V - self.source_resistance_ohm * current
            if abs(v_new - v) < 1e-9:
                v = v_new
                break
            v = v_new
        return v, current, v * current


# ------------------------------------------------------------------------------------------ suite
@dataclass
class SensorSuite:
    """The devices of one board, fed from a :class:`PlantState`.

    Parameters
    ----------
    seed : int
        Seeds every device's bias and noise (one child stream each).
    imu, ina : bool
        Which devices are fitted.
    load_cells : int
        HX711 channels fitted (0: none).
    power : ServoPowerModel
    noise_scale, bias_scale : float
        Multiply every noise sd / every bias and gain-error sd (1: datasheet-like, 0: ideal devices).
    """

    seed: int = 0
    imu: bool = True
    ina: bool = True
    load_cells: int = 0
    power: ServoPowerModel = field(default_factory=ServoPowerModel)
    noise_scale: float = 1.0
    bias_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("noise_scale", "bias_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(name, v, "a scale >= 0 (1: datasheet-like, 0: ideal)")
        if int(self.load_cells) != self.load_cells or not 0 <= self.load_cells <= 4:
            raise InputError("load_cells", self.load_cells, "an integer in 0..4")
        seqs = np.random.SeedSequence(int(self.seed)).spawn(2 + int(self.load_cells))
        self.mpu = MPU6050(np.random.default_rng(seqs[0]), noise_scale=self.noise_scale, bias_scale=self.bias_scale) if self.imu else None
        self.monitor = INA219(np.random.default_rng(seqs[1]), noise_scale=self.noise_scale, bias_scale=self.bias_scale) if self.ina else None
        self.cells = [HX711(np.random.default_rng(s), self.noise_scale, self.bias_scale) for s in seqs[2:]]
        self.last_bus: tuple[float, float, float] = (self.power.supply_V, 0.0, 0.0)

    def configure(self) -> None:
        """What the firmware does at boot (:data:`cauto_opt.drive.protocol.MPU6050_INIT`: wake, +-2 g,
        +-250 deg/s; the INA219's configuration and calibration registers)."""
        if self.mpu is not None:
            for reg, value in proto.MPU6050_INIT.items():
                self.mpu.write(reg, bytes((value,)))
        if self.monitor is not None:
            self.monitor.write(INA219.CONFIG, proto.INA219_CONFIG)
            self.monitor.write(INA219.CALIBRATION, proto.INA219_CALIBRATION)

    @property
    def sensor_set(self) -> proto.SensorSet:
        """What the handshake announces."""
        return proto.SensorSet(imu=self.imu, ina=self.ina, loadcells=len(self.cells))

    def update(self, state: PlantState) -> None:
        """Feed one instant of the plant to every device (one conversion each)."""
        self.last_bus = self.power.bus(state.servo_torques_Nm, state.servo_speeds_rad_s)
        if self.mpu is not None:
            self.mpu.update(state.specific_force_m_s2, state.angular_velocity_rad_s)
        if self.monitor is not None:
            v, i, _ = self.last_bus
            self.monitor.update(v, i)
        for k, cell in enumerate(self.cells):
            cell.update(state.tensions_N[k] if k < len(state.tensions_N) else 0.0)

    def raw(self) -> dict[str, tuple[int, ...] | None]:
        """The raw values the firmware reads: ``imu`` (ax, ay, az, gx, gy, gz), ``ina`` (bus, current,
        power register values), ``lc`` (counts); None for a device not fitted."""
        ina = None
        if self.monitor is not None:
            regs = [int.from_bytes(self.monitor.read(r), "big") for r in (INA219.BUS, INA219.CURRENT, INA219.POWER)]
            ina = (regs[0], regs[1] - 0x10000 if regs[1] & 0x8000 else regs[1], regs[2])
        return {"imu": self.mpu.raw() if self.mpu is not None else None, "ina": ina,
                "lc": tuple(c.raw() for c in self.cells) if self.cells else None}  # fmt: skip
