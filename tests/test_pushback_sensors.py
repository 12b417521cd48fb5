"""Pushback on the loop that will be built: a balance law on its sensors and estimator carries it too.

The pushback runs between the estimator and the state feedback, as firmware runs it: the duty from the
estimated wheel speed, the tilt on the estimated pitch. The design is designs/ride_pushback.toml on the
complementary filter of designs/complementary.toml (gyro, accelerometer and encoders)."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.controllers.pushback_wrapper import Pushback
from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design, parse_design, shipped_designs
from segctrl.envelope import pushback_study, ride_summary
from segctrl.errors import ControllerError, ParameterError
from segctrl.estimation.batch import EstimatedPolicy
from segctrl.estimation.loop import OutputFeedback
from segctrl.estimation.settings import loop_from_design
from segctrl.export.common import law_warnings
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.pushback import PushbackPolicy, engine_form, with_pushback
from segctrl.simulate.scenario import Scenario

SUB = 0.01


@pytest.fixture(scope="module")
def design():
    ride = load_design(shipped_designs()["ride_pushback"])
    comp = load_design(shipped_designs()["complementary"])
    estimator = comp.text[comp.text.index("[estimator]"):]
    return parse_design(ride.text + "\n" + estimator, source="ride_pushback_complementary.toml")


@pytest.fixture(scope="module")
def loop(design):
    return loop_from_design(design)


@pytest.fixture(scope="module")
def study(design):
    return pushback_study(design, 0, substep=SUB)


def test_the_loop_on_sensors_carries_the_pushback_of_its_law(loop):
    assert isinstance(loop, OutputFeedback) and isinstance(loop.controller, Pushback)
    assert loop.pushback() is not None and loop.pushback() == loop.controller.pushback()
    plain = loop.without_pushback()
    assert isinstance(plain, OutputFeedback) and plain.pushback() is None and plain.estimator is not loop.estimator
    # the analyses see the loop's law at zero tilt; the engine does not run that joined form
    assert loop.linear_form() is not None and engine_form(loop) is None and engine_form(plain) is not None


def test_the_engine_puts_the_pushback_between_the_estimator_and_the_law(loop):
    policy = with_pushback(loop.batch_policy(), loop)
    assert isinstance(policy, EstimatedPolicy) and isinstance(policy.inner, PushbackPolicy)
    assert simulate_batch(loop, None, [Scenario(t_end=0.2)] * 2).engine == "batch"
    with pytest.raises(ParameterError, match="does not run a pushback"):
        simulate_batch(loop, None, [Scenario(t_end=0.1)], engine="numba")


def test_stepped_and_batched_runs_on_sensors_are_the_same_run(design, loop):
    """OutputFeedback.step (estimator, then Pushback.step on the estimate) against the batched
    EstimatedPolicy around PushbackPolicy: the same run, tilt included (a 250 N push for 0.5 s: the
    current's term takes the duty above 80 %)."""
    sc = Scenario(t_end=4.0, pushes=((250.0, 0.5, 0.5),))
    one = simulate(loop, design.params, sc, substep=SUB)
    both = simulate_batch(loop, design.params, [sc, sc], substep=SUB, keep_trajectories=True)
    assert np.allclose(both.states[0], one.states, atol=1e-9, equal_nan=True)
    plain = simulate(loop.without_pushback(), design.params, sc, substep=SUB)
    assert np.nanmax(np.abs(one.states[:, 2] - plain.states[:, 2])) > 0.05  # the platform tilted back


def test_on_its_sensors_the_rider_who_wishes_30_kmh_is_held_and_without_it_nosedives(study):
    held, plain = ride_summary(study["with_pushback"]), ride_summary(study["without_pushback"])
    assert held["ok"] and not held["tipped"] and held["max_speed_kmh"] < 18.0
    assert plain["nosedive"] and plain["tip_direction"] == 1 and plain["max_speed_kmh"] > 20.0
    assert study["with_pushback"].measurement_names[0] == "encoder"  # it ran on the sensors


def test_a_pushback_around_a_loop_on_sensors_is_refused_with_the_way_round(loop):
    with pytest.raises(ControllerError, match="wrap its state-feedback law"):
        Pushback(loop.without_pushback(), settings=loop.pushback()[0], wheel_radius=0.127, stall_torque=50.8,
                 no_load_speed=45.0)


def test_the_export_of_the_loop_says_the_pushback_is_left_out(loop):
    (line,) = law_warnings(loop)
    assert line.startswith("warning:") and "pushback" in line


def test_the_state_feedback_design_still_builds_alone(design):
    assert isinstance(controller_from_design(design), Pushback)
