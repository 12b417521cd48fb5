"""One controller convention: get_params / clone / pickle, declared hooks, and signature = settings = docstring.

Every controller of tests/controller_cases.py CASES is cloned and pickled; the clone and
the unpickled copy must have the same gains and give the same closed loop, bit for bit.
"""

from __future__ import annotations

import inspect
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.errors import ControllerError
from tests.controller_cases import CASES, run_closed_loop

IDS = [c[0] for c in CASES]
FACTORIES = {c[0]: c[1] for c in CASES}


def _gains(ctrl) -> dict[str, np.ndarray]:
    form = ctrl.linear_form()
    if form is None and not ctrl.name.startswith("mpc"):  # a firmware law (refloat): its local linear law
        form = ctrl.local_linear_form()
    if form is not None:
        return {k: np.asarray(getattr(form, k)) for k in ("Ac", "Bc", "Cc", "Dc", "u0", "Aw", "z0", "bz")}
    return {"K": np.asarray(ctrl.K_), "P": np.asarray(ctrl.model_.P)}


def _assert_same(a, b) -> None:
    ga, gb = _gains(a), _gains(b)
    assert ga.keys() == gb.keys()
    for k in ga:
        assert np.array_equal(ga[k], gb[k]), k
    assert type(a) is type(b) and a.dt == b.dt and a.limits == b.limits
    ra = run_closed_loop(a, theta0=0.1, t_end=1.0)
    rb = run_closed_loop(b, theta0=0.1, t_end=1.0)
    assert np.array_equal(ra["states"], rb["states"])
    assert np.array_equal(ra["inputs"], rb["inputs"])


@pytest.fixture(scope="module")
def built() -> dict[str, object]:
    return {}


def _get(built: dict, cid: str):
    if cid not in built:
        built[cid] = FACTORIES[cid]()
    return built[cid]


@pytest.mark.parametrize("cid", IDS)
def test_get_params_reads_the_init_signature(cid, built):
    ctrl = _get(built, cid)
    sig = inspect.signature(type(ctrl).__init__)
    names = [p for p in sig.parameters if p != "self"]
    params = ctrl.get_params()
    assert list(params) == names
    assert names[0] == "plant"
    assert all(sig.parameters[n].kind is inspect.Parameter.KEYWORD_ONLY for n in names[1:])
    assert {"dt", "limits"} <= set(names)
    assert params["dt"] == ctrl.dt
    assert ctrl.get_params(deep=True).keys() >= params.keys()


@pytest.mark.parametrize("cid", IDS)
def test_clone_gives_identical_gains_and_closed_loop(cid, built):
    ctrl = _get(built, cid)
    twin = ctrl.clone()
    assert twin is not ctrl
    _assert_same(ctrl, twin)


@pytest.mark.parametrize("cid", IDS)
def test_pickle_round_trip_gives_identical_steps(cid, built):
    ctrl = _get(built, cid)
    copy = pickle.loads(pickle.dumps(ctrl))
    assert copy.get_params().keys() == ctrl.get_params().keys()
    _assert_same(ctrl, copy)
    # stepped after unpickling: the same inputs, step by step, as the original after a reset
    ctrl.reset()
    copy.reset()
    y = np.array([0.0, 0.1, 0.05, -0.1])
    for k in range(5):
        assert np.array_equal(ctrl.step(y, k * ctrl.dt, 0.2), copy.step(y, k * ctrl.dt, 0.2))


def test_clone_overrides_change_the_design():
    from segctrl.controllers import LQR

    a = LQR(max_state=[1.0, 1.0, 0.1, 0.5])
    b = a.clone(max_state=[1.0, 1.0, 0.05, 0.5])
    assert b.get_params()["max_state"] == [1.0, 1.0, 0.05, 0.5]
    assert not np.array_equal(a.K_, b.K_)
    assert np.array_equal(b.K_, LQR(max_state=[1.0, 1.0, 0.05, 0.5]).K_)
    with pytest.raises(ControllerError, match=r"max_sate.*did you mean 'max_state'"):
        a.clone(max_sate=[1.0, 1.0, 0.1, 0.5])


def test_unknown_keyword_names_the_closest_setting():
    from segctrl.controllers import PIDBeta

    with pytest.raises(ControllerError, match=r"unknown setting 'crosover'.*did you mean 'crossover'"):
        PIDBeta(crosover=12.0)


def test_mpc_settings_object_still_accepted_and_expanded():
    from segctrl.controllers.mpc_linear import LinearMPC
    from segctrl.controllers.mpc_settings import LinearMPCSettings

    ctrl = LinearMPC(settings=LinearMPCSettings(horizon=10, inputs="F_T"), theta_max=0.2)
    assert (ctrl.settings.horizon, ctrl.settings.inputs, ctrl.settings.theta_max) == (10, "F_T", 0.2)
    params = ctrl.get_params()
    assert params["settings"] is None and params["horizon"] == 10 and params["theta_max"] == 0.2
    assert ctrl.clone(horizon=50).settings.horizon == 50  # back to the default value: not swallowed
    assert ctrl.clone().settings == ctrl.settings
    with pytest.raises(ControllerError, match="expected LinearMPCSettings"):
        LinearMPC(settings={"horizon": 10})


def test_mpc_bryson_keywords_round_trip():
    from segctrl.controllers.mpc_linear import LinearMPC

    ctrl = LinearMPC(max_state=[1.0, 1.0, 0.1, 0.5], inputs="F_T")
    assert ctrl.get_params()["Q"] is None
    np.testing.assert_allclose(np.diag(ctrl.settings.Q_matrix), [1.0, 1.0, 100.0, 4.0])
    assert np.array_equal(ctrl.clone().K_, ctrl.K_)


# ----------------------------------------------------------------------------- hooks
def test_optional_hooks_are_declared_with_defaults():
    from segctrl.controllers import Controller, OpenLoop
    from segctrl.controllers.mpc_common import MPCBase

    for hook in ("set_rider_lean", "design_extras", "linear_form"):
        assert callable(getattr(Controller, hook))
    ol = OpenLoop()
    assert ol.set_rider_lean(0.1) is None
    assert ol.design_extras() == {}
    assert Controller.linear_form(ol) is None
    assert MPCBase.set_rider_lean is not Controller.set_rider_lean
    assert MPCBase.design_extras is not Controller.design_extras


def test_design_analysis_uses_the_hook_not_a_probe():
    import segctrl.design_analysis as design_analysis

    src = inspect.getsource(design_analysis)
    assert 'getattr(ctrl, "design_extras"' not in src
    assert "ctrl.design_extras(closed_loop=closed_loop)" in src


# ----------------------------------------------------------------------------- signature = table = docstring
def _doc_parameters(cls) -> list[str]:
    """Names in the numpydoc "Parameters" section of the class docstring ("a, b : float" -> a, b)."""
    doc = inspect.getdoc(cls) or ""
    lines = doc.splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "Parameters"
                     and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"})
    except StopIteration:
        return []
    names: list[str] = []
    for i in range(start + 2, len(lines)):
        ln = lines[i]
        if i + 1 < len(lines) and ln.strip() and set(lines[i + 1].strip()) == {"-"} and not ln.startswith(" "):
            break  # next section
        if ln and not ln.startswith(" "):
            head = ln.split(" : ")[0].strip()
            names += [n.strip().lstrip("*") for n in head.split(",")]
    return names


def _table_keys(cls) -> set[str]:
    """What a design file's [controller] table accepts for this class."""
    from segctrl.controllers.settings import COMMON_SETTINGS

    if getattr(cls, "settings_class", None) is not None and hasattr(cls, "settings_from_table"):
        from dataclasses import fields

        from segctrl.controllers.mpc_settings import _BRYSON_KEYS

        return {f.name for f in fields(cls.settings_class)} | set(_BRYSON_KEYS)
    return set(COMMON_SETTINGS) | set(cls.SETTINGS)


def _registered():
    from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class

    return [(kind, controller_class(kind)) for kind in CONTROLLER_TYPES]


@pytest.mark.parametrize("kind,cls", _registered(), ids=[k for k, _ in _registered()])
def test_signature_settings_table_and_docstring_list_the_same_names(kind, cls):
    sig = inspect.signature(cls.__init__).parameters
    keywords = {n for n, p in sig.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}
    compat = {"settings"} & keywords  # the MPCs' settings object (compatibility)
    assert list(sig)[1] == "plant"
    assert keywords - compat == _table_keys(cls), kind
    documented = _doc_parameters(cls)
    assert len(documented) == len(set(documented)), f"{kind}: a parameter documented twice"
    assert set(documented) == {"plant"} | keywords, kind


def test_docstring_parser_sees_a_missing_parameter():
    class Broken:
        """X.

        Parameters
        ----------
        plant : any
        a, b : float
            Two.

        Attributes
        ----------
        c : float
        """

    assert _doc_parameters(Broken) == ["plant", "a", "b"]


# ----------------------------------------------------------------------------- uncontrollable modes
def _both(A, B, discrete=False):
    from segctrl.analysis import controllability
    from segctrl.controllers.common import uncontrollable_modes
    from segctrl.linearization import LinearModel

    ctrl = uncontrollable_modes(np.asarray(A, float), np.asarray(B, float), discrete=discrete)
    res = controllability(LinearModel(np.asarray(A, float), np.asarray(B, float), dt=1.0 if discrete else None))
    ana = {(round(m["re"], 9), round(m["im"], 9), m["multiplicity"], m["kind"] == "stable")
           for m in res.uncontrollable_modes}
    mine = {(round(m["eigenvalue"].real, 9), round(m["eigenvalue"].imag, 9), m["multiplicity"], m["stable"])
            for m in ctrl}
    return mine, ana


def test_uncontrollable_modes_agree_on_the_beta_only_input_set():
    from segctrl.linearization import upright_closed_form

    m = upright_closed_form().select_inputs("beta")
    mine, ana = _both(m.A, m.B)
    assert mine == ana == {(0.0, 0.0, 2, False)}  # the double integrator of x, x_dot


def test_uncontrollable_modes_agree_on_a_textbook_case():
    # two decoupled first-order lags, the input drives only the first: the mode at -2 is hidden (stable)
    A = np.diag([-1.0, -2.0])
    B = np.array([[1.0], [0.0]])
    mine, ana = _both(A, B)
    assert mine == ana == {(-2.0, 0.0, 1, True)}
    # discrete: z = 1.5 hidden, not stable
    mine, ana = _both(np.diag([0.5, 1.5]), B, discrete=True)
    assert mine == ana == {(1.5, 0.0, 1, False)}
    # controllable: nothing hidden
    assert _both([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]]) == (set(), set())


# ----------------------------------------------------------------------------- laws over valid settings
_dev = st.floats(min_value=0.05, max_value=5.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(max_state=st.lists(_dev, min_size=4, max_size=4), max_input=_dev,
       dt=st.sampled_from([0.005, 0.01, 0.02]), beta=st.floats(min_value=-0.2, max_value=0.2))
def test_clone_and_pickle_reproduce_any_lqr_design(max_state, max_input, dt, beta):
    """For every valid setting: get_params returns what was given, and clone / pickle give the same gain."""
    from segctrl.controllers import LQR

    kw = {"max_state": max_state, "max_input": [100.0 * max_input], "dt": dt, "beta": beta}
    ctrl = LQR(**kw)
    params = ctrl.get_params()
    assert all(params[k] == v for k, v in kw.items())
    assert np.array_equal(ctrl.clone().K_, ctrl.K_)
    assert np.array_equal(pickle.loads(pickle.dumps(ctrl)).K_, ctrl.K_)
    assert ctrl.clone(**params).get_params().keys() == params.keys()


@settings(max_examples=15, deadline=None)
@given(crossover=st.floats(min_value=8.0, max_value=20.0), phase_margin=st.floats(min_value=35.0, max_value=60.0))
def test_clone_reproduces_any_tuned_pid(crossover, phase_margin):
    from segctrl.controllers import PIDBeta

    try:
        ctrl = PIDBeta(crossover=crossover, phase_margin=phase_margin)
    except ControllerError:  # a target the structure cannot reach is refused, not cloned
        return
    twin = ctrl.clone()
    assert twin.gains_ == ctrl.gains_
    form, form2 = ctrl.linear_form(), twin.linear_form()
    assert all(np.array_equal(getattr(form, k), getattr(form2, k)) for k in ("Ac", "Bc", "Cc", "Dc", "u0", "Aw"))
