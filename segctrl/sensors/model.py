r"""The sensor set of a transporter: pitch-rate gyro, two-axis accelerometer, wheel encoders.

Each sensor is a frozen, validated dataclass whose defaults state their source. The sensors
are sampled at the controller's instants (the controller reads the latest sample); a noise
density :math:`N` (unit/sqrt(Hz)) of a sensor delivering ``sample_rate`` samples per second
(its anti-alias low-pass at half that rate) gives a white sequence of standard deviation
:math:`\sigma = N\sqrt{f_s/2}` per reading.

The sensor vector the controller receives, shape (4,):

``[encoder (m), gyro (rad/s), accel_t (m/s^2), accel_n (m/s^2)]``

* ``encoder``: quantized wheel travel, the nearest of ``counts_per_rev`` edges per wheel turn
  (:func:`~segctrl.sensors.law.encoder_reading`). It measures the *wheel*: on the slip plant
  :meth:`~segctrl.plant.slip.SlipPlant.measure` gives R * wheel angle, which runs away from the
  ground position while the wheel skids. Speed is obtained by the estimators by *differencing*
  successive readings (then filtering), not by timing edges.
* ``gyro``: pitch rate with scale-factor error, constant bias, bias random walk, white noise and
  saturation (:func:`~segctrl.sensors.law.gyro_reading`).
* ``accel_t``, ``accel_n``: specific force at the mounting point on the body's forward and
  body-axis directions (:func:`~segctrl.sensors.law.specific_force`), plus bias and white noise,
  saturated at the full scale.

:meth:`SensorSet.table` gives the per-run parameter rows the engine's kernels read
(:data:`SENSOR_COLUMNS`); :meth:`SensorSet.linear_output` the linearized sensor model the
linear estimators are designed on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_T_END
from segctrl.errors import ParameterError
from segctrl.validation import Choice, Interval

__all__ = [
    "CHANNEL_SENSOR",
    "DEG",
    "SAMPLED_KEYS",
    "SAMPLE_RATE_RANGE",
    "SENSOR_CHANNELS",
    "SENSOR_COLUMNS",
    "SENSOR_NAMES",
    "SENSOR_TABLES",
    "Accelerometer",
    "Gyro",
    "SensorFaults",
    "SensorSet",
    "WheelEncoder",
]

DEG = math.pi / 180.0
#: Standard gravity (m/s^2), for accelerometer ranges and noise quoted in g.
G0 = 9.80665
#: Physical bounds of the sensors' fields (their CONSTRAINTS), with their reasons:
#:
#: - noise densities from 1e-12 (an all but ideal sensor, a thousand times below navigation-grade
#:   parts: a ring-laser gyro's 0.001 deg/sqrt(h) is 5e-9 rad/s/sqrt(Hz), a servo accelerometer's
#:   1 ug/sqrt(Hz) 1e-5 m/s^2/sqrt(Hz); a zero noise makes the filters' measurement covariance
#:   singular) up to 0.1 rad/s/sqrt(Hz) and
#:   1 m/s^2/sqrt(Hz), two and three decades above the MPU-6050's (at 200 Hz, a reading's noise of
#:   1 rad/s and 10 m/s^2: a gyro bias range and a g);
#: - a gyro bias random walk up to 1 rad/s/sqrt(s): it leaves the bias range (+-1 rad/s) within a
#:   second;
#: - full scales of 0.1-100 rad/s (MEMS gyros range +-250 to +-4000 deg/s, 4.4-70 rad/s) and
#:   1-1e4 m/s^2 (accelerometers range +-2 g to +-400 g for shock sensing, 20-3900 m/s^2; below 1 g
#:   the accelerometer saturates on gravity alone);
#: - sample rates of 1 Hz to 100 kHz (:data:`SAMPLE_RATE_RANGE`; MEMS output data rates reach 32 kHz);
#: - encoder counts per wheel turn up to 1e8 (the finest absolute encoders have 2^24, 1.7e7);
#: - fault times and lengths up to the longest run (:data:`segctrl.constants.MAX_T_END`, 3600 s); a
#:   dropout start of inf means none.
SAMPLE_RATE_RANGE = Interval(1.0, 1e5, unit="Hz")
#: The sensor vector's channels and units.
SENSOR_CHANNELS: tuple[tuple[str, str], ...] = (("encoder", "m"), ("gyro", "rad/s"), ("accel_t", "m/s^2"),
                                                ("accel_n", "m/s^2"))



def _check(obj: Any) -> None:
    """Check every field of a sensor dataclass against its declared constraint (``CONSTRAINTS``)."""
    prefix = type(obj).__name__.lower()
    for f in fields(obj):
        c = obj.CONSTRAINTS.get(f.name)
        if c is None:
            continue
        value = getattr(obj, f.name)
        checked = c.check(f"{prefix}.{f.name}", value)
        object.__setattr__(obj, f.name, checked)


@dataclass(frozen=True)
class Gyro:
    """Pitch-rate gyro (MEMS, MPU-6050 class).

    Attributes
    ----------
    noise_density : float
        Rate noise density (rad/s/sqrt(Hz)); default 0.005 deg/s/sqrt(Hz), the MPU-6000/6050
        product specification (rev. 3.4, table 6.1).
    bias : float
        Constant bias (rad/s); default 0.5 deg/s, an assumed residual after the start-up
        calibration at rest (uncalibrated, the part's zero-rate output is within +-20 deg/s).
    bias_random_walk : float
        Rate random walk of the bias (rad/s/sqrt(s)); default 0.01 deg/s/sqrt(s), an assumed
        consumer-MEMS figure (the datasheet gives none).
    scale_error : float
        Scale-factor error (fraction); default 0 (nominal; the datasheet's tolerance is +-3 %).
    full_scale : float
        Saturation (rad/s); default 250 deg/s (FS_SEL = 0).
    sample_rate : float
        Output data rate (Hz); default 200 Hz (digital low-pass at 98 Hz).
    """

    noise_density: float = 0.005 * DEG
    bias: float = 0.5 * DEG
    bias_random_walk: float = 0.01 * DEG
    scale_error: float = 0.0
    full_scale: float = 250.0 * DEG
    sample_rate: float = 200.0

    #: Each field's allowed range, declared once (checked here, shown by the studio's form).
    CONSTRAINTS: ClassVar[dict[str, Interval | Choice]] = {
        "noise_density": Interval(1e-12, 0.1, unit="rad/s/sqrt(Hz)"),
        "bias": Interval(-1.0, 1.0, unit="rad/s"),
        "bias_random_walk": Interval(0.0, 1.0, unit="rad/s/sqrt(s)"),
        "scale_error": Interval(-0.5, 0.5, unit="-"),
        "full_scale": Interval(0.1, 100.0, unit="rad/s"),
        "sample_rate": SAMPLE_RATE_RANGE}

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True)
class Accelerometer:
    """Two-axis accelerometer on the pitching body (forward and body axis).

    Attributes
    ----------
    noise_density : float
        Noise density (m/s^2/sqrt(Hz)); default 400 ug/sqrt(Hz), the MPU-6050 product
        specification (table 6.2).
    bias : float
        Bias on both axes (m/s^2); default 0.02 m/s^2, an assumed residual after calibration
        (uncalibrated, the zero-g offset is within +-50 mg; 0.02 m/s^2 is about 0.12 deg of tilt).
    full_scale : float
        Saturation (m/s^2); default 2 g (AFS_SEL = 0).
    height : float
        Mounting height above the axle along the body axis (m); default 0.1 m, an assumed board
        position in the platform.
    tilt : float
        Mounting tilt of the sensor's axes about the pitch axis (rad); default 0.
    sample_rate : float
        Output data rate (Hz); default 200 Hz.
    """

    noise_density: float = 400e-6 * G0
    bias: float = 0.02
    full_scale: float = 2.0 * G0
    height: float = 0.1
    tilt: float = 0.0
    sample_rate: float = 200.0

    #: Each field's allowed range, declared once (checked here, shown by the studio's form).
    CONSTRAINTS: ClassVar[dict[str, Interval | Choice]] = {
        "noise_density": Interval(1e-12, 1.0, unit="m/s^2/sqrt(Hz)"),
        "bias": Interval(-5.0, 5.0, unit="m/s^2"),
        "full_scale": Interval(1.0, 1e4, unit="m/s^2"),
        "height": Interval(-2.0, 2.0, unit="m"),
        "tilt": Interval(-0.5, 0.5, unit="rad"),
        "sample_rate": SAMPLE_RATE_RANGE}

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True)
class WheelEncoder:
    """Wheel encoders: hub-motor hall sensors.

    Attributes
    ----------
    counts_per_rev : int
        Counts per wheel revolution; default 90: 6 hall states per electrical revolution
        times 15 pole pairs (a typical 10-inch hub motor).
    speed : str
        How speed is obtained: ``"difference"`` (successive readings differenced over one
        controller sample, then filtered by the estimator).
    """

    counts_per_rev: int = 90
    speed: str = "difference"

    #: Each field's allowed range, declared once (checked here, shown by the studio's form).
    CONSTRAINTS: ClassVar[dict[str, Interval | Choice]] = {
        "counts_per_rev": Interval(1, 100_000_000, integer=True, unit="counts/rev"),
        "speed": Choice(("difference",))}

    def __post_init__(self) -> None:
        _check(self)

    def step(self, wheel_radius: float) -> float:
        """Wheel travel per count (m)."""
        return 2.0 * math.pi * float(wheel_radius) / self.counts_per_rev


@dataclass(frozen=True)
class SensorFaults:
    """Sensor faults during a run (none by default).

    Attributes
    ----------
    gyro_bias_step : float
        A step in the gyro bias (rad/s) at ``gyro_bias_step_time``; 0 for none.
    gyro_bias_step_time : float
        When the bias step happens (s).
    encoder_dropout_time : float
        Start of an encoder dropout (s): the reading freezes at its last value; inf for none.
    encoder_dropout_length : float
        Length of the dropout (s).
    """

    gyro_bias_step: float = 0.0
    gyro_bias_step_time: float = 0.0
    encoder_dropout_time: float = math.inf
    encoder_dropout_length: float = 0.0

    #: Each field's allowed range, declared once (checked here).
    CONSTRAINTS: ClassVar[dict[str, Interval | Choice]] = {
        "gyro_bias_step": Interval(-1.0, 1.0, unit="rad/s"),
        "gyro_bias_step_time": Interval(0.0, MAX_T_END, unit="s"),
        "encoder_dropout_time": Interval(0.0, math.inf, finite=False, unit="s"),
        "encoder_dropout_length": Interval(0.0, MAX_T_END, unit="s")}

    def __post_init__(self) -> None:
        _check(self)


#: The Monte Carlo [uncertainty] keys of the sensors (segctrl.robustness.uncertainty).
SAMPLED_KEYS: tuple[str, ...] = ("gyro_bias", "gyro_noise_density", "accel_noise_density", "encoder_counts",
                                 "imu_tilt", "gyro_bias_step", "gyro_bias_step_time", "encoder_dropout_time",
                                 "encoder_dropout_length", "accel_full_scale")
#: The sensors a transporter can have fitted (:attr:`SensorSet.fitted`), in the canonical order.
SENSOR_NAMES: tuple[str, ...] = ("gyro", "accelerometer", "encoder")
#: The ``[sensors.<name>]`` tables of a design file and the dataclass each one is read into.
SENSOR_TABLES: dict[str, Any] = {"gyro": Gyro, "accelerometer": Accelerometer, "encoder": WheelEncoder,
                                  "faults": SensorFaults}
#: Which sensor each channel of the sensor vector comes from.
CHANNEL_SENSOR: dict[str, str] = {"encoder": "encoder", "gyro": "gyro", "accel_t": "accelerometer",
                                  "accel_n": "accelerometer"}

#: The per-run parameter columns the kernels read (:meth:`SensorSet.table`), in order.
SENSOR_COLUMNS: tuple[str, ...] = (
    "gyro_std", "gyro_bias", "gyro_rw_std", "gyro_scale", "gyro_max", "acc_std", "acc_bias", "acc_max",
    "mount_height", "sin_tilt", "cos_tilt", "enc_step", "bias_step", "bias_step_time", "dropout_time",
    "dropout_end", "gravity", "sin_slope", "cos_slope")


@dataclass(frozen=True)
class SensorSet:
    """The transporter's sensors (the ``[sensors]`` design table).

    Attributes
    ----------
    gyro : Gyro
    accelerometer : Accelerometer
    encoder : WheelEncoder
    faults : SensorFaults
    fitted : tuple of str
        The sensors the transporter has, of :data:`SENSOR_NAMES` (default all three; stored in
        that order). The sensor vector keeps its four channels; an estimator uses only the
        channels of fitted sensors and refuses to run without a sensor it needs.
    """

    gyro: Gyro = field(default_factory=Gyro)
    accelerometer: Accelerometer = field(default_factory=Accelerometer)
    encoder: WheelEncoder = field(default_factory=WheelEncoder)
    faults: SensorFaults = field(default_factory=SensorFaults)
    fitted: tuple[str, ...] = SENSOR_NAMES

    def __post_init__(self) -> None:
        for name, cls in (("gyro", Gyro), ("accelerometer", Accelerometer), ("encoder", WheelEncoder),
                          ("faults", SensorFaults)):
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"sensors.{name}: expected a {cls.__name__}, got "
                                     f"{type(getattr(self, name)).__name__}")
        fitted = self.fitted
        if isinstance(fitted, str) or not isinstance(fitted, (list, tuple)):
            raise ParameterError(f"sensors.fitted = {fitted!r}: must be a list of sensor names, some of "
                                 f"{', '.join(SENSOR_NAMES)}")
        choice = Choice(SENSOR_NAMES)
        names = [choice.check("sensors.fitted", v) for v in fitted]
        if not names:
            raise ParameterError(f"sensors.fitted = []: name at least one sensor of {', '.join(SENSOR_NAMES)}")
        if len(set(names)) != len(names):
            raise ParameterError(f"sensors.fitted = {list(fitted)!r}: names a sensor twice")
        object.__setattr__(self, "fitted", tuple(n for n in SENSOR_NAMES if n in names))

    def has(self, sensor: str) -> bool:
        """Whether ``sensor`` (one of :data:`SENSOR_NAMES`) is fitted."""
        return sensor in self.fitted

    def missing(self, required: tuple[str, ...] | list[str]) -> list[str]:
        """The sensors of ``required`` that are not fitted, in the canonical order."""
        return [n for n in SENSOR_NAMES if n in required and n not in self.fitted]

    def replace(self, **changes: Any) -> SensorSet:
        """A copy with some sensors replaced."""
        return replace(self, **changes)

    def with_gyro_bias(self, bias: float) -> SensorSet:
        """A copy whose gyro has the constant bias ``bias`` (rad/s)."""
        return replace(self, gyro=replace(self.gyro, bias=bias))

    def check_rate(self, dt: float) -> None:
        """Every sensor delivers a sample per controller period dt (s): ParameterError otherwise."""
        for name, sensor in (("gyro", self.gyro), ("accelerometer", self.accelerometer)):
            if sensor.sample_rate * dt < 1.0 - 1e-9:
                raise ParameterError(f"sensors.{name}.sample_rate = {sensor.sample_rate:g} Hz: must be >= the "
                                     f"controller rate 1/dt = {1.0 / dt:g} Hz")

    def noise_std(self) -> tuple[float, float, float]:
        """Per-reading standard deviations (gyro rad/s, accelerometer m/s^2, gyro bias walk per s)."""
        g, a = self.gyro, self.accelerometer
        return (g.noise_density * math.sqrt(0.5 * g.sample_rate), a.noise_density * math.sqrt(0.5 * a.sample_rate),
                g.bias_random_walk)

    def row(self, dt: float, wheel_radius: float, gravity: float, slope: float = 0.0) -> dict[str, float]:
        """The kernel parameters of one run (:data:`SENSOR_COLUMNS`) at controller period dt (s)."""
        g, a, f = self.gyro, self.accelerometer, self.faults
        gyro_std, acc_std, rw = self.noise_std()
        return {
            "gyro_std": gyro_std, "gyro_bias": g.bias, "gyro_rw_std": rw * math.sqrt(dt),
            "gyro_scale": g.scale_error, "gyro_max": g.full_scale, "acc_std": acc_std, "acc_bias": a.bias,
            "acc_max": a.full_scale, "mount_height": a.height, "sin_tilt": math.sin(a.tilt),
            "cos_tilt": math.cos(a.tilt), "enc_step": self.encoder.step(wheel_radius),
            "bias_step": f.gyro_bias_step, "bias_step_time": f.gyro_bias_step_time,
            "dropout_time": f.encoder_dropout_time,
            "dropout_end": f.encoder_dropout_time + f.encoder_dropout_length, "gravity": float(gravity),
            "sin_slope": math.sin(slope), "cos_slope": math.cos(slope)}

    def table(self, n: int, dt: float, params: Any, slope: Any = 0.0,
              per_run: Any = None) -> NDArray[np.float64]:
        """Per-run kernel parameters, shape (n, len(SENSOR_COLUMNS)).

        Parameters
        ----------
        n : int
            Runs.
        dt : float
            Controller period (s).
        params : TransporterParams or BatchParams
            Wheel radius (m) and gravity (m/s^2), scalars or per run.
        slope : float or array of shape (n,)
            Ground slope (rad) of each run.
        per_run : mapping of str to array of shape (n,), optional
            Per-run sensor values (Monte Carlo samples), by the [uncertainty] keys of
            :data:`SAMPLED_KEYS`; other keys are ignored.
        """
        self.check_rate(dt)
        base = self.row(dt, 1.0, 1.0)
        out = np.empty((n, len(SENSOR_COLUMNS)))
        for j, name in enumerate(SENSOR_COLUMNS):
            out[:, j] = base[name]
        radius = np.broadcast_to(np.asarray(params.wheel_radius, dtype=float), (n,))
        out[:, SENSOR_COLUMNS.index("enc_step")] = 2.0 * np.pi * radius / self.encoder.counts_per_rev
        out[:, SENSOR_COLUMNS.index("gravity")] = np.broadcast_to(np.asarray(params.gravity, dtype=float), (n,))
        sl = np.broadcast_to(np.asarray(slope, dtype=float), (n,))
        out[:, SENSOR_COLUMNS.index("sin_slope")] = np.sin(sl)
        out[:, SENSOR_COLUMNS.index("cos_slope")] = np.cos(sl)
        cols = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in (per_run or {}).items()
                if k in SAMPLED_KEYS}
        c = SENSOR_COLUMNS.index
        if "gyro_bias" in cols:
            out[:, c("gyro_bias")] = cols["gyro_bias"]
        if "gyro_noise_density" in cols:
            out[:, c("gyro_std")] = cols["gyro_noise_density"] * math.sqrt(0.5 * self.gyro.sample_rate)
        if "accel_noise_density" in cols:
            out[:, c("acc_std")] = cols["accel_noise_density"] * math.sqrt(0.5 * self.accelerometer.sample_rate)
        if "encoder_counts" in cols:
            out[:, c("enc_step")] = 2.0 * np.pi * radius / cols["encoder_counts"]
        if "imu_tilt" in cols:
            out[:, c("sin_tilt")], out[:, c("cos_tilt")] = np.sin(cols["imu_tilt"]), np.cos(cols["imu_tilt"])
        if "gyro_bias_step" in cols:
            out[:, c("bias_step")] = cols["gyro_bias_step"]
        if "gyro_bias_step_time" in cols:
            out[:, c("bias_step_time")] = cols["gyro_bias_step_time"]
        if "encoder_dropout_time" in cols:
            out[:, c("dropout_time")] = cols["encoder_dropout_time"]
        if "encoder_dropout_time" in cols or "encoder_dropout_length" in cols:
            length = cols.get("encoder_dropout_length", self.faults.encoder_dropout_length)
            out[:, c("dropout_end")] = out[:, c("dropout_time")] + length
        if "accel_full_scale" in cols:
            out[:, c("acc_max")] = cols["accel_full_scale"]
        return out

    def measurement_variance(self, wheel_radius: float) -> NDArray[np.float64]:
        """Variances of the four channels' errors: quantization step^2/12, gyro and accelerometer noise."""
        gyro_std, acc_std, _ = self.noise_std()
        q = self.encoder.step(wheel_radius)
        return np.array([q * q / 12.0, gyro_std ** 2, acc_std ** 2, acc_std ** 2])

    def linear_output(self, model: Any, gravity: float, *, theta_star: float = 0.0) -> tuple[NDArray[np.float64], ...]:
        r"""The sensor vector linearized about the upright rest with pitch ``theta_star``.

        :math:`y_k \approx y^* + C (s_k - s^*) + D (u_{k-1} - u^*)`: the accelerometer reads
        the accelerations under the input held over the previous interval. Nominal sensors
        (no bias, scale error or mounting tilt; gyro bias handled by the estimator).

        Parameters
        ----------
        model : LinearModel
            Continuous model (A, B) of [x, x_dot, theta, theta_dot] and [F_T, beta].
        gravity : float
            g (m/s^2).
        theta_star : float
            Equilibrium pitch (rad).

        Returns
        -------
        C : ndarray of shape (4, 4)
        D : ndarray of shape (4, 2)
        y_star : ndarray of shape (4,)
        """
        A, B = np.asarray(model.A, dtype=float), np.asarray(model.B, dtype=float)
        h, g = self.accelerometer.height, float(gravity)
        st, ct = math.sin(theta_star), math.cos(theta_star)
        C = np.zeros((4, 4))
        D = np.zeros((4, 2))
        C[0, 0] = 1.0
        C[1, 3] = 1.0
        C[2] = ct * A[1] + h * A[3]
        C[2, 2] -= g * ct
        D[2] = ct * B[1] + h * B[3]
        C[3] = st * A[1]
        C[3, 2] -= g * st
        D[3] = st * B[1]
        return C, D, np.array([0.0, 0.0, -g * st, g * ct])
