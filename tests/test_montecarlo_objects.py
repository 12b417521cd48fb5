"""Controller objects built in Python run in a campaign like the same controller from a design file.

On every executor (serial, spawned processes, Dask) an LQR object with the design file's
settings gives the design file's store rows and summary, bit for bit; the store records
each label's class and parameters, so a resume refuses another controller under a label.
"""

from __future__ import annotations

import pickle

import pytest
from mc_support import DESIGN

from segctrl.design import parse_design
from segctrl.robustness.campaign import ControllerChoice, resolve_controllers, run_campaign
from segctrl.robustness.store import ResultStore, StoreError

#: the test campaign, shortened: 2 s runs
SHORT = DESIGN.replace("t_end = 3.0", "t_end = 2.0")
SAMPLES = 20
SETTINGS = {"inputs": "F_T", "discrete": True, "dt": 0.01, "max_state": [1.0, 1.0, 0.1, 0.5], "max_input": [100.0]}


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("obj") / "mc_test.toml"
    path.write_text(SHORT)
    return parse_design(SHORT, source=str(path))


def lqr_object(design):
    from segctrl.controllers import LQR

    return LQR(design.params, **SETTINGS)


def rows(path, label):
    with ResultStore.open(path) as db:
        return db.rows(label)


def numbers(summary):
    """The summary without the re-run command lines (they name the design file, or none for an object)."""
    out = {k: v for k, v in summary.items() if k != "worst"}
    out["worst"] = [{k: v for k, v in row.items() if k not in ("simulate", "rerun")} for row in summary["worst"]]
    return out


@pytest.fixture(scope="module")
def from_file(design, tmp_path_factory):
    path = tmp_path_factory.mktemp("file") / "file.sqlite"
    return path, run_campaign(design, samples=SAMPLES, store=path, chunk_size=8)


def test_object_serial_equals_design_file(design, from_file, tmp_path):
    ref_path, ref = from_file
    obj = lqr_object(design)
    res = run_campaign(design, samples=SAMPLES, store=tmp_path / "o.sqlite", chunk_size=8, controllers=[obj])
    assert list(res.controllers) == ["lqr"]
    assert rows(tmp_path / "o.sqlite", "lqr") == rows(ref_path, "lqr")
    assert numbers(res.controllers["lqr"]) == numbers(ref.controllers["lqr"])
    obj.reset()  # the object itself was not run: the campaign designs its own copies


def test_object_on_processes_equals_design_file(design, from_file, tmp_path):
    from segctrl.robustness.executors import ProcessExecutor

    ref_path, ref = from_file
    with ProcessExecutor(workers=2) as ex:
        res = run_campaign(design, samples=SAMPLES, store=tmp_path / "p.sqlite", chunk_size=5, executor=ex,
                           controllers=[lqr_object(design)])
    assert rows(tmp_path / "p.sqlite", "lqr") == rows(ref_path, "lqr")
    assert numbers(res.controllers["lqr"]) == numbers(ref.controllers["lqr"])


def test_object_on_dask_equals_design_file(design, from_file, tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    from segctrl.robustness.executors import DaskExecutor

    ref_path, ref = from_file
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = run_campaign(design, samples=SAMPLES, store=tmp_path / "d.sqlite", chunk_size=10,
                           executor=DaskExecutor(client=client), controllers=[("lqr", lqr_object(design))])
    assert rows(tmp_path / "d.sqlite", "lqr") == rows(ref_path, "lqr")
    assert numbers(res.controllers["lqr"]) == numbers(ref.controllers["lqr"])


def test_objects_mix_with_names_and_are_labelled(design, tmp_path):
    from segctrl.controllers import LQR

    soft = LQR(design.params, **{**SETTINGS, "max_input": [50.0]})
    choices = resolve_controllers(design, ["open_loop", ("lqr_soft", soft), lqr_object(design)])
    assert [c.label for c in choices] == ["open_loop", "lqr_soft", "lqr"]
    assert choices[1].cls == "segctrl.controllers.lq:LQR" and choices[1].params["max_input"] == [50.0]
    task = pickle.loads(pickle.dumps(choices[1].task()))
    assert ControllerChoice(**task).build(None).K_.tolist() == soft.K_.tolist()
    with pytest.raises(Exception, match="duplicate controller"):
        resolve_controllers(design, ["design", lqr_object(design)])
    with pytest.raises(Exception, match="neither a name"):
        resolve_controllers(design, [42])


def test_store_records_the_controller_and_resume_checks_it(design, tmp_path):
    from segctrl.controllers import LQR

    path = tmp_path / "r.sqlite"
    run_campaign(design, samples=8, store=path, chunk_size=8, controllers=[lqr_object(design)])
    with ResultStore.open(path) as db:
        rec = db.controllers_run()["lqr"]
    assert rec["class"] == "segctrl.controllers.lq:LQR"
    assert rec["params"]["max_state"] == [1.0, 1.0, 0.1, 0.5] and rec["params"]["dt"] == 0.01
    again = run_campaign(design, samples=8, store=path, resume=True, controllers=[lqr_object(design)])
    assert again.ran == 0
    other = LQR(design.params, **{**SETTINGS, "max_input": [50.0]})
    with pytest.raises(StoreError, match=r"controller 'lqr' was run with other settings \(parameters max_input\)"):
        run_campaign(design, samples=8, store=path, resume=True, controllers=[other])
    # the design file's own LQR is the same controller as the object: the resume accepts it
    assert run_campaign(design, samples=8, store=path, resume=True).ran == 0


def test_campaign_errors_name_the_parameter(design, tmp_path):
    from segctrl.errors import SegctrlError
    from segctrl.robustness.executors import ExecutorError, ProcessExecutor, make_executor

    with pytest.raises(SegctrlError, match=r"^samples = 0: must be >= 1$"):
        run_campaign(design, samples=0, store=tmp_path / "x.sqlite")
    with pytest.raises(SegctrlError, match=r"^seed = -1: must be >= 0$"):
        run_campaign(design, seed=-1, store=tmp_path / "x.sqlite")
    with pytest.raises(SegctrlError, match=r"^chunk_size = 0: must be >= 1$"):
        run_campaign(design, chunk_size=0, store=tmp_path / "x.sqlite")
    with pytest.raises(ExecutorError, match=r"^workers = 0: must be >= 1$"):
        make_executor("processes", workers=0)
    with pytest.raises(ExecutorError, match=r"^workers = -2: must be >= 1$"):
        ProcessExecutor(workers=-2)
    with pytest.raises(ExecutorError, match=r"^scheduler = 'tcp://x:1': needs the dask executor"):
        make_executor("serial", scheduler="tcp://x:1")
