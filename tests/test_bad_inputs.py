"""The bad-input table (issue 14): every bad input a person can give the CLI, a config or a
block's constructor, with the exact message it gets.

``CASES`` is data: one :class:`Case` per bad input (an id, the surface, what is wrong, the call,
the expected result, the exact message). The tests are parametrized over it:

* ``CLI``: ``dnnism_drake.cli.main(argv)`` in-process must return (or exit with) status 2 and
  print exactly one line on stderr (no traceback), equal to the message. The experiment's
  ``run`` is replaced by one that fails the test: no case may start a simulation.
* ``config`` / ``block``: the call (a Python expression, evaluated in :data:`NAMESPACE`) must
  raise exactly the exception type with exactly the message (``str(err)``). A ``sim:`` case
  runs a few steps with one input port fed NaN and must stop with a SimulationError naming
  the block and the time.

Placeholders: ``{tmp}`` is the test's tmp_path (files of ``Case.files`` are made there first),
``{known}`` the registered experiment names (the line must start with the text before
``{known}`` and then list every name, in order). The README section (``## Bad input``) is made
from the same table (:func:`markdown_table`); :func:`test_readme_lists_every_bad_input`
keeps the two in step.

A case with ``pending`` needs a library fix in a file this table's author does not own (the
text says which); it is a strict xfail until the fix lands, then the mark must go.
"""

import dataclasses
import io
import math
import re
from pathlib import Path

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError, SimulationError

REPO = Path(__file__).resolve().parents[1]

DIR = object()   #: a value in Case.files: make a folder


def _npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@dataclasses.dataclass(frozen=True)
class Case:
    """One bad input.

    Attributes:
        id: short unique name (the pytest id).
        where: ``"CLI"``, ``"config"`` or ``"block"``.
        wrong: what is wrong, in words (the README's "input" column starts with it).
        call: CLI: the argv list after ``dnnism-drake``; else a Python expression.
        expect: 2 (CLI exit status) or the exception type.
        message: the exact message (CLI: the one stderr line).
        files: files to make under ``{tmp}`` first: name -> str / bytes / DIR.
        pending: a library fix still to be made (file: what); the case is a strict xfail.
    """

    id: str
    where: str
    wrong: str
    call: object
    expect: object
    message: str
    files: dict = dataclasses.field(default_factory=dict)
    pending: str = ""


def cli(id, wrong, argv, message, **kw) -> Case:
    return Case(id, "CLI", wrong, list(argv), 2, "dnnism-drake: " + message, **kw)


def api(id, where, wrong, call, exc, message, **kw) -> Case:
    return Case(id, where, wrong, call, exc, message, **kw)


RUN = ["run", "duffing-smc", "--out", "{tmp}/out"]
PENDING_CONFIG = "experiments/config.py load_config (the patch in the report of issue 14)"

CASES: list[Case] = [
    # ------------------------------------------------------------------ CLI: arguments
    cli("cli-run-no-name", "`run` without an experiment name", ["run"],
        "the following arguments are required: name"),
    cli("cli-unknown-experiment", "an experiment name that is not registered", ["run", "no-such-experiment"],
        "unknown experiment 'no-such-experiment'; known: {known}"),
    cli("cli-unknown-option", "an option `run` does not have", ["run", "duffing-smc", "--bogus"],
        "unrecognized arguments: --bogus"),
    cli("cli-duration-text", "--duration that is not a number", [*RUN, "--duration", "abc"],
        "argument --duration: invalid float value: 'abc'"),
    cli("cli-duration-negative", "a negative duration", [*RUN, "--duration", "-1"],
        "DuffingSmcConfig.duration=-1.0 must be > 0 seconds"),
    cli("cli-duration-zero", "a zero duration", [*RUN, "--duration", "0"],
        "DuffingSmcConfig.duration=0.0 must be > 0 seconds"),
    cli("cli-duration-nan", "a NaN duration", [*RUN, "--duration", "nan"],
        "DuffingSmcConfig.duration=nan is not allowed"),
    cli("cli-duration-inf", "an infinite duration", [*RUN, "--duration", "inf"],
        "DuffingSmcConfig.duration=inf must be > 0 seconds"),
    # ------------------------------------------------------------------ CLI: --set
    cli("cli-set-unknown-field", "--set of a field that does not exist", [*RUN, "--set", "plant.nosuch=3"],
        "unknown field 'plant.nosuch': plant has fields ['eta_d', 'x0']"),
    cli("cli-set-subfield-of-number", "--set of a sub-field of a number", [*RUN, "--set", "period.x=3"],
        "unknown field 'period.x': 'period' has no sub-fields"),
    cli("cli-set-no-equals", "--set without `=`", [*RUN, "--set", "period"],
        "override 'period' must look like dotted.key=value"),
    cli("cli-set-empty-key", "--set with an empty key", [*RUN, "--set", "=3"],
        "override '=3' has an empty key"),
    cli("cli-set-text-for-float", "wrong type: text for a float", [*RUN, "--set", "period=abc"],
        "bad value in --set period=abc: expected float (could not convert string to float: 'abc')"),
    cli("cli-set-float-for-int", "wrong type: 2.5 for an integer", [*RUN, "--set", "save_every=2.5"],
        "bad value in --set save_every=2.5: expected int (Expected a <class 'int'> value for 'save_every' but "
        "instead got yaml data of type <class 'float'> (2.5))"),
    cli("cli-set-text-for-bool", "wrong type: text for a bool", [*RUN, "--set", "fixed_step=maybe"],
        "bad value in --set fixed_step=maybe: expected bool (Expected a <class 'bool'> value for 'fixed_step' but "
        "instead got yaml data of type <class 'str'> ('maybe'))"),
    cli("cli-set-number-for-section", "wrong type: a number for a section (a nested config)",
        [*RUN, "--set", "plant=3"],
        "bad value in --set plant=3: plant is a section (DuffingConfig); set one of its fields "
        "(plant.eta_d=..., plant.x0=...) or give a mapping {eta_d: ..., x0: ...}"),
    cli("cli-gain-negative", "a negative switching gain", [*RUN, "--set", "rhos=[0.5, -0.5]"],
        "DuffingSmcConfig: rhos[1]=-0.5 must be finite and > 0"),
    cli("cli-gains-empty", "an empty list of gains", [*RUN, "--set", "rhos=[]"],
        "DuffingSmcConfig.rhos=[] must list at least one gain"),
    cli("cli-period-zero", "a zero sampling period", [*RUN, "--set", "period=0"],
        "DuffingSmcConfig: period=0.0 must be finite and > 0"),
    cli("cli-period-negative", "a negative sampling period", [*RUN, "--set", "period=-1e-4"],
        "DuffingSmcConfig: period=-0.0001 must be finite and > 0"),
    cli("cli-step-above-period", "an integrator step longer than the sampling period",
        [*RUN, "--set", "max_step=1e-3"],
        "DuffingSmcConfig: max_step=0.001 must be <= period=0.0001 (every controller sample must be an "
        "integration point)"),
    cli("cli-unknown-integrator", "an integrator Drake does not have", [*RUN, "--set", "integrator=rk99"],
        "DuffingSmcConfig: integrator='rk99'; allowed: ['bogacki_shampine3', 'cenic', 'explicit_euler', "
        "'implicit_euler', 'radau1', 'radau3', 'runge_kutta2', 'runge_kutta3', 'runge_kutta5', "
        "'semi_explicit_euler', 'velocity_implicit_euler']"),
    cli("cli-x0-wrong-size", "an initial state of the wrong size", [*RUN, "--set", "plant.x0=[0.5]"],
        "DuffingConfig: x0 has size 1; expected 2"),
    cli("cli-x0-nan", "NaN in the initial state", [*RUN, "--set", "plant.x0=[.nan, 0]"],
        "DuffingConfig: x0 has non-finite entries: [nan, 0.0]"),
    cli("cli-x0-inf", "inf in the initial state", [*RUN, "--set", "plant.x0=[0, .inf]"],
        "DuffingConfig: x0 has non-finite entries: [0.0, inf]"),
    cli("cli-set-point-wrong-size", "a set point of the wrong size", [*RUN, "--set", "x_ref=[1, 2, 3]"],
        "DuffingSmcConfig: x_ref has size 3; expected 2"),
    cli("cli-window-reversed", "a metrics window that ends before it starts", [*RUN, "--set", "window=[5, 1]"],
        "DuffingSmcConfig.window=[5.0, 1.0] must satisfy 0 <= t0 < t1"),
    cli("cli-config-cmd-bad-override", "`config` with a bad override", ["config", "duffing-smc", "--set", "period=-1"],
        "DuffingSmcConfig: period=-1.0 must be finite and > 0"),
    # ------------------------------------------------------------------ CLI: --config files
    cli("cli-config-missing", "--config of a file that does not exist", [*RUN, "--config", "{tmp}/missing.yaml"],
        "config file '{tmp}/missing.yaml' does not exist"),
    cli("cli-config-is-folder", "--config of a folder", [*RUN, "--config", "{tmp}/cfg"],
        "config file '{tmp}/cfg' is a folder; give --config a YAML file", files={"cfg": DIR}),
    cli("cli-config-invalid-yaml", "--config of a file that is not valid YAML", [*RUN, "--config", "{tmp}/c.yaml"],
        "config file '{tmp}/c.yaml' is not valid YAML: expected ',' or ']', but got '<stream end>' "
        "(line 2, column 1)", files={"c.yaml": "rhos: [0.5, 0.7\n"}),
    cli("cli-config-binary", "--config of a binary file", [*RUN, "--config", "{tmp}/c.yaml"],
        "config file '{tmp}/c.yaml' is not valid YAML: unacceptable character #x0000: special characters are "
        "not allowed (position 2)", files={"c.yaml": b"PK\x00\x03\x04binary"}),
    cli("cli-config-unknown-key", "--config with a key the config does not have", [*RUN, "--config", "{tmp}/c.yaml"],
        "DuffingSmcConfig: The fields ['nosuch'] were unknown to the schema", files={"c.yaml": "nosuch: 1\n"}),
    cli("cli-config-wrong-type", "--config with a value of the wrong type", [*RUN, "--config", "{tmp}/c.yaml"],
        "DuffingSmcConfig.rhos='hello' in config file '{tmp}/c.yaml': expected list[float] "
        "(could not convert string to float: 'h')", files={"c.yaml": "rhos: hello\n"}),
    cli("cli-config-root-list", "--config whose YAML is a list, not a mapping", [*RUN, "--config", "{tmp}/c.yaml"],
        "DuffingSmcConfig: YAML root was a <class 'list'> but should have been a dict", files={"c.yaml": "- 1\n- 2\n"}),
    # ------------------------------------------------------------------ CLI: the results folder
    cli("cli-out-holds-run", "--out of a folder that already holds a run", RUN,
        "results folder '{tmp}/out' already holds a run (its config.yaml / metrics.json); pass --overwrite to "
        "replace it, or --out another folder", files={"out": DIR, "out/config.yaml": "duration: 1.0\n"}),
    cli("cli-out-holds-more", "--overwrite of a folder holding more than a run", [*RUN, "--overwrite"],
        "results folder '{tmp}/out' holds more than a run (notes.tex, thesis); not emptying it: remove them or "
        "use another --out",
        files={"out": DIR, "out/metrics.json": "{}\n", "out/notes.tex": "mine", "out/thesis": DIR}),
    cli("cli-out-is-file", "--out of a file", ["run", "duffing-smc", "--out", "{tmp}/a_file"],
        "results folder '{tmp}/a_file' is a file; give --out a folder", files={"a_file": "x"}),
    cli("cli-out-cannot-create", "--out under a file (the folder cannot be created)",
        ["run", "duffing-smc", "--out", "{tmp}/a_file/out"],
        "cannot create the results folder '{tmp}/a_file/out': Not a directory", files={"a_file": "x"}),
    cli("cli-show-not-a-run", "`show` of a folder without metrics.json", ["show", "{tmp}/empty"],
        "'{tmp}/empty' is not a run folder: no metrics.json inside", files={"empty": DIR}),
    cli("cli-show-corrupt-metrics", "`show` of a run whose metrics.json is not JSON", ["show", "{tmp}/run"],
        "'{tmp}/run/metrics.json' is not valid JSON: Expecting property name enclosed in double quotes "
        "(line 1, column 2)", files={"run": DIR, "run/metrics.json": "{bad"}),
    # ---- sweep (dnnism_drake.experiments.sweep): every check runs before any cell or folder is made
    cli("cli-sweep-nothing-to-sweep", "`sweep` with neither --grid nor --seeds",
        ["sweep", "duffing-dnn-ism", "--out", "{tmp}/sw"],
        "empty sweep: give at least one --grid key=v1,v2,... or --seeds N"),
    cli("cli-sweep-empty-grid", "a --grid key with no values", ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=",
                                                                "--out", "{tmp}/sw"],
        "--grid plant.eta_d: empty value in ''; give at least one value, comma-separated (e.g. plant.eta_d=0.5,1,2)"),
    cli("cli-sweep-grid-no-equals", "a --grid item without =", ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d",
                                                                "--out", "{tmp}/sw"],
        "--grid 'plant.eta_d' must look like dotted.key=v1,v2,..."),
    cli("cli-sweep-unknown-key", "a sweep key that does not exist",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.nope=1,2", "--out", "{tmp}/sw"],
        "unknown field 'plant.nope': plant has fields ['eta_d', 'x0']"),
    cli("cli-sweep-bad-value", "a grid value of the wrong type (named with its cell)",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1,x", "--out", "{tmp}/sw"],
        "sweep cell plant.eta_d=x: bad value in --set plant.eta_d=x: expected float (could not convert string to "
        "float: 'x')"),
    cli("cli-sweep-invalid-value", "a grid value the config refuses (a negative damping)",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1,-1", "--out", "{tmp}/sw"],
        "sweep cell plant.eta_d=-1: DuffingConfig.eta_d=-1.0 must be finite and >= 0 (a damping)"),
    cli("cli-sweep-duplicate-value", "a grid value given twice (two cells, one config)",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1,1.0", "--out", "{tmp}/sw"],
        "sweep cells 0 and 1 (plant.eta_d=1.0) have the same config; a grid value is given twice"),
    cli("cli-sweep-key-twice", "the same key in two --grid items",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1", "--grid", "plant.eta_d=2", "--out", "{tmp}/sw"],
        "--grid plant.eta_d is given twice; put all its values in one --grid"),
    cli("cli-sweep-key-in-set-too", "a key both swept and fixed",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1,2", "--set", "plant.eta_d=3", "--out", "{tmp}/sw"],
        "sweep key 'plant.eta_d' is both in the grid and in --set; give it in one place"),
    cli("cli-sweep-negative-seeds", "a negative seed count", ["sweep", "duffing-dnn-ism", "--seeds", "-1",
                                                              "--out", "{tmp}/sw"],
        "sweep seeds=-1 must be >= 0 (the number of seeds 0 .. N-1)"),
    cli("cli-sweep-seeds-without-seed-field", "--seeds for an experiment without a seed",
        ["sweep", "duffing-smc", "--seeds", "2", "--out", "{tmp}/sw"],
        "experiment 'duffing-smc' has no seed field; give --seed-key dotted.field with --seeds, or leave --seeds out"),
    cli("cli-sweep-zero-workers", "--workers 0", ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1",
                                                  "--workers", "0", "--out", "{tmp}/sw"],
        "sweep workers=0 must be an integer >= 1"),
    cli("cli-sweep-address-without-ray", "a Ray cluster address for the local backend",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1", "--address", "ray://head:10001", "--out", "{tmp}/sw"],
        "sweep address='ray://head:10001' needs backend='ray' (got 'local')"),
    cli("cli-sweep-unknown-backend", "a backend that does not exist",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1", "--backend", "slurm"],
        "argument --backend: invalid choice: 'slurm' (choose from 'local', 'ray')"),
    cli("cli-sweep-out-holds-a-run", "a sweep into the folder of a single run",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1", "--out", "{tmp}/run"],
        "sweep folder '{tmp}/run' holds a single run (config.yaml / metrics.json), not a sweep; give --out another "
        "folder", files={"run": DIR, "run/metrics.json": "{}\n"}),
    cli("cli-sweep-out-foreign", "a sweep into a folder of other files",
        ["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=1", "--out", "{tmp}/mine"],
        "sweep folder '{tmp}/mine' is not empty and holds no sweep.json; give --out a new or empty folder",
        files={"mine": DIR, "mine/notes.tex": "mine"}),

    # ------------------------------------------------------------------ configs (API)
    api("cfg-wrong-size", "config", "load_config: a vector of the wrong size",
        "load_config(DuffingConfig, data='x0: [1, 2, 3]')", ConfigError, "DuffingConfig: x0 has size 3; expected 2"),
    api("cfg-unknown-nested-key", "config", "load_config: an unknown key in a section",
        "load_config(DuffingSmcConfig, data='plant: {nosuch: 1}')", ConfigError,
        "DuffingSmcConfig.plant={'nosuch': 1} in the config text: expected DuffingConfig (The fields ['nosuch'] "
        "were unknown to the schema)"),
    api("cfg-nan-scalar", "config", "apply_overrides: NaN for a finite scalar",
        "apply_overrides(DuffingSmcConfig(), ['h_amplitude=.nan'])", ConfigError,
        "DuffingSmcConfig.h_amplitude=nan must be finite"),
    api("cfg-mpc-state-box-empty", "config", "MPC state box with lower > upper (infeasible X_c)",
        "apply_overrides(duffing_mpc_config(), ['x_lo=[2.0, -1.57]'])", ConfigError,
        "DnnMpcConfig: the x box is empty in entry 0: x_lo[0]=2.0 >= x_hi[0]=1.8; need x_lo < x_hi"),
    api("cfg-mpc-tightened-state-box-empty", "config", "MPC threshold varsigma so large that the tightened X_c~ is empty",
        "apply_overrides(duffing_mpc_config(), ['varsigma=5.0'])", ConfigError, "DnnMpcConfig: the tightened state box is empty in entry 0 (margin 4.75, box [-1.8, 1.8]); "
        "reduce varsigma, the horizon or the period"),
    api("cfg-mpc-input-box-without-0", "config", "MPC input box that does not contain 0",
        "apply_overrides(duffing_mpc_config(), ['u_lo=[1.0]'])", ConfigError,
        "DnnMpcConfig: the input box u_lo=[1.0], u_hi=[10.0] must contain 0 strictly ((6.21): U compact and "
        "contains 0)"),
    api("cfg-mpc-tightened-input-box-empty", "config", "MPC switching gain larger than the input box (U~ empty)",
        "apply_overrides(duffing_mpc_config(), ['rho1=20.0'])", ConfigError, "DnnMpcConfig: the tightened input box is empty in entry 0: rho1=20.0, rho2=0.05 leave "
        "nothing of [-10.0, 10.0]"),
    api("cfg-mpc-R-not-definite", "config", "MPC input weight R = 0 (not positive definite)",
        "apply_overrides(duffing_mpc_config(), ['R=[[0.0]]'])", ConfigError, "DnnMpcConfig.R=[[0.0]] must be positive definite (smallest eigenvalue 0)"),
    api("cfg-mpc-horizon-zero", "config", "MPC horizon 0",
        "apply_overrides(duffing_mpc_config(), ['horizon=0'])", ConfigError,
        "DnnMpcConfig.horizon=0 must be a positive integer (N >= 1; 20 in §6.2.3)"),
    api("cfg-cbf-input-ball-empty", "config", "CLF/CBF-QP gain rho1 >= the input radius (U~ empty)",
        "tank_clf_cbf_qp_config(rho1=0.6)", ConfigError,
        "tank_clf_cbf_qp_config(literal): rho1=0.6 must be < u_bar=0.5 (else U~ is empty)"),
    api("cfg-cbf-filter-box-empty", "config", "CBF filter input box with lower > upper",
        "CbfFilterConfig(input_set='box', lower=[1.0], upper=[0.0]).validate(1)", ConfigError,
        "CbfFilterConfig: lower=[1.0] must be < upper=[0.0] in every entry (else the input box is empty)"),
    api("cfg-joint-box-empty", "config", "scheme-A joint box whose lower bound exceeds the upper",
        "planar_panda_constrained_config(box=JointBoxConfig(times=[0.0], lower=[[0.5, -1.0, -1.0]], "
        "upper=[[0.4, 1.0, 1.0]])).validate()", ConfigError, "ConstrainedNominalConfig.box.lower[0][0]=0.5 >= "
        "ConstrainedNominalConfig.box.upper[0][0]=0.4: the admissible box on [0.0, ...) s is empty; need lower < upper"),
    api("cfg-dnn-ism-period-zero", "config", "DNN-ISM sampling period 0",
        "apply_overrides(duffing_config(), ['period=0.0'])", ConfigError, "DnnIsmConfig: period=0.0 must be finite and > 0"),
    api("cfg-dnn-ism-negative-rate", "config", "DNN-ISM negative learning rate",
        "apply_overrides(duffing_config(), ['phi.learning_rate=-1.0'])", ConfigError, "NetworkConfig: learning_rate=-1.0 must be finite and >= 0"),
    api("cfg-dnn-ism-negative-gain", "config", "DNN-ISM negative switching gain",
        "apply_overrides(duffing_config(), ['gain.rho1=-0.2'])", ConfigError, "GainConfig: rho1=-0.2 must be finite and > 0"),
    # ------------------------------------------------------------------ blocks: constructors
    api("blk-smc-C-shape", "block", "SMC surface with more rows than columns",
        "SmcBaseline([[1, 1], [1, 1], [1, 1]], 0.5, 1e-3)", ConfigError,
        "SmcBaseline: C has shape (3, 2); expected m x n with 1 <= m <= n"),
    api("blk-smc-rho-negative", "block", "SMC negative gain", "SmcBaseline([1, 1], -0.5, 1e-3)", ConfigError,
        "SmcBaseline: rho=-0.5 must have every entry finite and > 0"),
    api("blk-smc-rho-size", "block", "SMC one gain per component, wrong count",
        "SmcBaseline([[1, 0], [0, 1]], [0.5, 0.5, 0.5], 1e-3)", ConfigError,
        "SmcBaseline: rho=[0.5, 0.5, 0.5] must be a scalar or have size m = 2"),
    api("blk-smc-period-zero", "block", "SMC period 0", "SmcBaseline([1, 1], 0.5, 0.0)", ConfigError,
        "SmcBaseline: period=0.0 must be finite and > 0"),
    api("blk-smc-law", "block", "SMC unknown law", "SmcBaseline([1, 1], 0.5, 1e-3, law='tanh')", ConfigError,
        "SmcBaseline: law='tanh' must be one of ('sign', 'boundary_layer')"),
    api("blk-dnn-ism-no-config", "block", "DNN-ISM controller without a config", "DnnIsmController()", ConfigError,
        "DnnIsmController(dnn_ism): a config is required (the controller has no plant-neutral gains); start from a "
        "preset: duffing_config() (§5.5.1), panda_sim_config() (§5.5.2), or a DnnIsmConfig with every "
        "plant-specific field set"),
    api("blk-levant-L-not-set", "block", "Levant differentiator without its Lipschitz constant",
        "LevantDifferentiator(order=1, period=1e-3)", ConfigError, "LevantDifferentiatorConfig: L=nan must be finite and > 0"),
    api("blk-filter-mu-zero", "block", "average-control filter time constant 0",
        "AverageControlFilter(mu=0.0)", ConfigError, "AverageControlFilter(average_control): mu=0.0 must be finite and > 0"),
    api("blk-duffing-x0-nan", "block", "Duffing plant with NaN in x(0)",
        "DuffingPlant(DuffingConfig(x0=[math.nan, 0.0]))", ConfigError,
        "DuffingConfig: x0 has non-finite entries: [nan, 0.0]"),
    api("blk-duffing-set-state-size", "block", "Duffing set_state of the wrong size",
        "DuffingPlant().set_state(None, [1.0, 2.0, 3.0])", ConfigError, "DuffingPlant.set_state: x has size 3; expected 2"),
    api("blk-tank-x0-inf", "block", "double tank with inf in x(0)",
        "DoubleTankPlant(DoubleTankConfig(x0=[math.inf, 0.3]))", ConfigError, "DoubleTankConfig: x0 has non-finite entries: [inf, 0.3]"),
    api("blk-mpc-no-aux", "block", "MPC without its auxiliary law", "DnnMpc(duffing_mpc_config())", ConfigError,
        "DnnMpc(mpc).aux=None: give a DuffingNominalConfig (5.71) or a FeedbackLinearizingNominalConfig (5.73) for "
        "the auxiliary law (6.38)"),
    api("blk-cbf-num-states", "block", "CLF/CBF-QP with a state size its barrier does not have",
        "ClfCbfQp(tank_clf_cbf_qp_config(), num_states=3, period=5e-4)", ConfigError, "ClfCbfQp(clf_cbf_qp): num_states=3 must be >= 1 and equal len(barrier.center)=2"),
    api("blk-constrained-box-size", "block", "scheme-A box on 3 joints for a 2-joint plant",
        "ConstrainedNominal(planar_panda_constrained_config(), num_positions=2)", ConfigError, "ConstrainedNominal(constrained_nominal).config.box has 3 bounds per row; expected m=2"),
    api("blk-sensor-fault-period", "block", "sensor-fault injector period 0",
        "SensorFaultInjector(FaultProfile(terms=[step_term([0.1, 0.2])]), period=0.0)", ConfigError, "SensorFaultInjector: period=0.0 must be finite and > 0"),
    api("blk-actuator-fault-size", "block", "actuator-fault profile of another size than the port",
        "ActuatorFaultInjector(FaultProfile(terms=[step_term([0.1, 0.2])]), size=3)", ConfigError, "ActuatorFaultInjector: size=3 but profile has 2 channels"),
    api("blk-drl-folder", "block", "DRL actor path that is a folder", "DrlSensorFaultEstimator('{tmp}/actor')",
        ConfigError, "load_actor('{tmp}/actor'): the path is a folder; expected an actor .npz file",
        files={"actor": DIR}),
    api("blk-drl-missing", "block", "DRL actor file that does not exist", "DrlSensorFaultEstimator('{tmp}/actor.npz')",
        ConfigError, "load_actor('{tmp}/actor.npz'): cannot read the file as .npz ([Errno 2] No such file or "
        "directory: '{tmp}/actor.npz')"),
    api("blk-drl-not-npz", "block", "DRL actor file that is not an .npz", "DrlSensorFaultEstimator('{tmp}/actor.npz')",
        ConfigError, "load_actor('{tmp}/actor.npz'): not a .npz archive (the file does not start with the zip "
        "signature); expected an actor written by numpy.savez", files={"actor.npz": "W0: [1, 2]\n"}),
    api("blk-drl-other-npz", "block", "DRL actor .npz that holds other arrays",
        "DrlSensorFaultEstimator('{tmp}/actor.npz')", ConfigError,
        "load_actor('{tmp}/actor.npz'): unknown key 'a' (shape (3,), dtype float64); allowed: W0, b0, ..., "
        "obs_mean, obs_std, action_low, action_high, obs_clip and 0-d metadata strings",
        files={"actor.npz": _npz_bytes(a=np.zeros(3))}),
    # ------------------------------------------------------------------ blocks: NaN during a simulation
    api("sim-smc-nan-x", "block", "sim: NaN on the SMC's x from t = 2.5 ms (Ts = 1 ms)",
        "simulate_with_nan(SmcBaseline([1, 1], 0.5, 1e-3), 'x', t_nan=2.5e-3)", SimulationError,
        "SmcBaseline: non-finite sigma at t = 0.003 s"),
    api("sim-dnn-ism-nan-x", "block", "sim: NaN on the DNN-ISM's x from t = 0.25 ms (Ts = 0.1 ms)",
        "simulate_with_nan(DnnIsmController(duffing_config(), name='ctrl'), 'x', t_nan=2.5e-4, duration=5e-4)",
        SimulationError, "ctrl: non-finite x at t = 0.0003 s"),
    api("sim-duffing-nan-u", "block", "sim: NaN on the Duffing plant's u from t = 0 (error-controlled RK3)",
        "simulate_with_nan(DuffingPlant(), 'u', t_nan=0.0)", SimulationError, "DuffingPlant: non-finite u at t = 0 s"),
    api("sim-duffing-nan-h", "block", "sim: NaN on the Duffing plant's h from t = 2.5 ms (RK2, step 1 ms)",
        "simulate_with_nan(DuffingPlant(), 'h', t_nan=2.5e-3, fixed_step=1e-3)", SimulationError,
        "DuffingPlant: non-finite h at t = 0.003 s"),
    api("sim-tank-nan-u", "block", "sim: NaN on the double tank's u from t = 0",
        "simulate_with_nan(DoubleTankPlant(), 'u', t_nan=0.0)", SimulationError,
        "DoubleTankPlant: non-finite u at t = 0 s"),
    api("sim-switching-nan-sigma", "block", "sim: NaN on the switching law's sigma (outputs read at 5 ms)",
        "simulate_with_nan(DiscontinuousControl(), 'sigma', t_nan=0.0)", SimulationError,
        "discontinuous_control: non-finite sigma at t = 0.005 s"),
    api("sim-gain-nan-u-n", "block", "sim: NaN on the gain's u_n (outputs read at 0.5 ms)",
        "simulate_with_nan(DiscontinuousGain(duffing_config().gain), 'u_n', t_nan=0.0, duration=5e-4)",
        SimulationError, "gain: non-finite u_n at t = 0.0005 s"),
    api("sim-supervisor-nan-sigma", "block", "sim: NaN on the phase supervisor's sigma",
        "simulate_with_nan(PhaseSupervisor(), 'sigma', t_nan=2.5e-4, duration=5e-4)", SimulationError,
        "supervisor: non-finite sigma at t = 0.0003 s"),
    api("sim-nominal-nan-f-hat", "block", "sim: NaN on the nominal law's f_hat (outputs read at 5 ms)",
        "simulate_with_nan(DuffingNominal(), 'f_hat', t_nan=0.0)", SimulationError,
        "nominal: non-finite f_hat at t = 0.005 s"),
    api("sim-mpc-nan-x", "block", "sim: NaN on the MPC's x from t = 0",
        "simulate_with_nan(DnnMpc(duffing_mpc_config(), DuffingNominalConfig()), 'x', t_nan=0.0, duration=0.01)",
        SimulationError, "mpc: non-finite x at t = 0 s"),
    api("sim-clf-cbf-qp-nan-x", "block", "sim: NaN on the CLF/CBF-QP's x from t = 0",
        "simulate_with_nan(ClfCbfQp(tank_clf_cbf_qp_config(), num_states=2, period=5e-4), 'x', t_nan=0.0)",
        SimulationError, "clf_cbf_qp: non-finite x at t = 0 s"),
    api("sim-constrained-nan-B-hat", "block", "sim: NaN on scheme A's B_hat from t = 0.25 ms",
        "simulate_with_nan(ConstrainedNominal(planar_panda_constrained_config(), num_positions=3), 'B_hat', "
        "t_nan=2.5e-4, duration=5e-4)", SimulationError, "constrained_nominal: non-finite B_hat at t = 0.0003 s"),
]


# ---------------------------------------------------------------- the harness of the sim: cases
def simulate_with_nan(system, port: str, *, t_nan: float, duration: float = 5e-3, fixed_step: float | None = None):
    """Feeds every vector input of ``system`` 0.1 (entry-wise) and ``port`` NaN in its first entry
    from ``t_nan`` on, simulates ``duration`` s, then evaluates every vector output (so that a
    feedthrough block computes once more at the end)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantVectorSource

    class NanFrom(LeafSystem):
        def __init__(self, size):
            super().__init__()
            self.DeclareVectorOutputPort("y", size, self._calc)

        def _calc(self, context, out):
            v = np.full(out.size(), 0.1)
            if context.get_time() >= t_nan:
                v[0] = np.nan
            out.SetFromVector(v)

    builder = DiagramBuilder()
    builder.AddSystem(system)
    for i in range(system.num_input_ports()):
        p = system.get_input_port(i)
        src = NanFrom(p.size()) if p.get_name() == port else ConstantVectorSource(np.full(p.size(), 0.1))
        builder.Connect(builder.AddSystem(src).get_output_port(0), p)
    sim = Simulator(builder.Build())
    if fixed_step is not None:
        from pydrake.systems.analysis import ResetIntegratorFromFlags

        ResetIntegratorFromFlags(sim, "runge_kutta2", fixed_step)
        sim.get_mutable_integrator().set_fixed_step_mode(True)
    sim.AdvanceTo(duration)
    ctx = system.GetMyContextFromRoot(sim.get_context())
    for i in range(system.num_output_ports()):
        system.get_output_port(i).Eval(ctx)


def _namespace() -> dict:
    from dnnism_drake.control.cbf import ClfCbfQp
    from dnnism_drake.control.cbf_math import CbfFilterConfig, tank_clf_cbf_qp_config
    from dnnism_drake.control.constraints import ConstrainedNominal
    from dnnism_drake.control.constraints_math import JointBoxConfig, planar_panda_constrained_config
    from dnnism_drake.control.differentiator import LevantDifferentiator
    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.control.dnn_ism_math import duffing_config
    from dnnism_drake.control.gains import DiscontinuousGain, PhaseSupervisor
    from dnnism_drake.control.mpc import DnnMpc
    from dnnism_drake.control.mpc_math import duffing_mpc_config
    from dnnism_drake.control.nominal import DuffingNominal
    from dnnism_drake.control.nominal_math import DuffingNominalConfig
    from dnnism_drake.control.smc import SmcBaseline
    from dnnism_drake.control.switching import AverageControlFilter, DiscontinuousControl
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.experiments import apply_overrides, load_config
    from dnnism_drake.faults.injectors import ActuatorFaultInjector, SensorFaultInjector
    from dnnism_drake.faults.profiles import FaultProfile, step_term
    from dnnism_drake.observers.drl import DrlSensorFaultEstimator
    from dnnism_drake.plants.double_tank import DoubleTankConfig, DoubleTankPlant
    from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant

    ns = dict(locals())
    ns.update(math=math, np=np, simulate_with_nan=simulate_with_nan)
    return ns


def _known() -> str:
    from dnnism_drake.experiments import list_experiments

    return ", ".join(name for name, _ in list_experiments())


def _fill(text: str, tmp: Path) -> str:
    return text.replace("{tmp}", str(tmp))


def _make_files(case: Case, tmp: Path) -> None:
    for name, content in case.files.items():   # in order: a folder before the files in it
        p = tmp / name
        if content is DIR:
            p.mkdir(parents=True, exist_ok=True)
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


def _marks(case: Case):
    return [pytest.mark.xfail(strict=True, reason=f"pending library fix: {case.pending}")] if case.pending else []


def _params(where):
    return [pytest.param(c, id=c.id, marks=_marks(c)) for c in CASES if c.where in where]


def _must_not_run(config, results, progress):
    raise AssertionError("a bad-input case reached the simulation")


@pytest.fixture
def no_runs(monkeypatch):
    """Every experiment's ``run`` fails the test: a bad input must be refused before it.

    ``find_experiment`` is replaced wherever a module of the package holds it (the CLI, the
    runner and the sweep import it by name)."""
    import sys

    # Load every module that imports find_experiment by name BEFORE patching: one first imported
    # while the patch is on would keep the guarded function after the test (and stop later tests' runs).
    import dnnism_drake.cli  # noqa: F401
    import dnnism_drake.experiments.runner  # noqa: F401
    import dnnism_drake.experiments.sweep  # noqa: F401
    from dnnism_drake.experiments import registry

    real = registry.find_experiment
    guarded = lambda name: dataclasses.replace(real(name), run=_must_not_run)  # noqa: E731
    for mod in list(sys.modules.values()):
        if getattr(mod, "__name__", "").startswith("dnnism_drake") and getattr(mod, "find_experiment", None) is real:
            monkeypatch.setattr(mod, "find_experiment", guarded)


# ---------------------------------------------------------------- the tests
def test_the_table_is_well_formed():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids)), "duplicate ids"
    assert len(CASES) >= 30
    for c in CASES:
        assert c.where in ("CLI", "config", "block"), c.id
        assert "?" != c.message and "\n" not in c.message, c.id
        assert (c.expect == 2) == (c.where == "CLI"), c.id
        if c.where == "CLI":
            assert isinstance(c.call, list) and c.message.startswith("dnnism-drake: "), c.id
        else:
            assert isinstance(c.call, str) and isinstance(c.expect, type) and issubclass(c.expect, Exception), c.id
    surfaces = {c.where for c in CASES}
    assert surfaces == {"CLI", "config", "block"}


def test_the_guard_stops_a_valid_run(no_runs, tmp_path, capsys):
    """The ``no_runs`` guard itself: a valid command reaches ``run`` and fails there."""
    from dnnism_drake.cli import main

    with pytest.raises(AssertionError, match="reached the simulation"):
        main(["run", "duffing-smc", "--out", str(tmp_path / "out"), "--no-progress", "--duration", "0.001"])


@pytest.mark.parametrize("case", _params(("CLI",)))
def test_cli_bad_input_is_one_line_exit_2(case, tmp_path, capsys, no_runs):
    from dnnism_drake.cli import main

    _make_files(case, tmp_path)
    argv = [_fill(a, tmp_path) for a in case.call]
    try:
        status = main(argv)
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    if "{known}" in case.message:   # the registry grows: every name, in order, after the fixed text
        head = _fill(case.message.split("{known}")[0], tmp_path)
        assert len(lines) == 1 and lines[0].startswith(head), lines
        assert lines[0][len(head):].startswith(_known()), lines
    else:
        assert lines == [_fill(case.message, tmp_path)]
    assert status == 2


@pytest.mark.parametrize("case", _params(("config", "block")))
def test_api_bad_input_raises_the_exact_message(case, tmp_path):
    _make_files(case, tmp_path)
    with pytest.raises(Exception) as info:
        eval(_fill(case.call, tmp_path), _namespace())
    assert type(info.value) is case.expect, f"{type(info.value).__name__}: {info.value}"
    assert str(info.value) == _fill(case.message, tmp_path)


# ---------------------------------------------------------------- the README section
def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _shown_call(case: Case) -> str:
    if case.where == "CLI":
        import shlex

        return "dnnism-drake " + " ".join(shlex.quote(a) if a != "" else "''" for a in case.call)
    return case.call


def _shown_message(case: Case) -> str:
    """The message as the README shows it (placeholders kept as `{tmp}` / `{known}`)."""
    return case.message


def _code(text: str) -> str:
    ticks = "``" if "`" in text else "`"
    pad = " " if "`" in text else ""
    return f"{ticks}{pad}{_md_cell(text)}{pad}{ticks}"


def markdown_table() -> str:
    """The ``## Bad input`` section of README.md, made from :data:`CASES`."""
    lines = ["## Bad input", "",
             "Every bad input below is refused with one message that names the field, the value and what is "
             "allowed: the CLI prints it as one line on stderr and exits with status 2 (no traceback), the "
             "library raises `ConfigError` (or, for NaN/inf during a simulation, `SimulationError` naming the "
             "block and the time); `{tmp}` stands for your folder, `{known}` for the experiment names. The "
             "table is `tests/test_bad_inputs.py`'s `CASES`, which checks each message exactly.", "",
             "| case | where | input | result (message) |", "|---|---|---|---|"]
    for c in CASES:
        result = "exit 2" if c.where == "CLI" else c.expect.__name__
        lines.append(f"| {c.id} | {c.where} | {_md_cell(c.wrong)}: {_code(_shown_call(c))} | "
                     f"{result}: {_code(_shown_message(c))} |")
    return "\n".join(lines) + "\n"


def test_markdown_table_has_one_row_per_case():
    rows = [ln for ln in markdown_table().splitlines() if ln.startswith("| ") and not ln.startswith("| case")]
    assert len(rows) == len(CASES)
    for row, c in zip(rows, CASES):
        assert row.startswith(f"| {c.id} | {c.where} |")
        assert row.count(" | ") == 3 + row.count("\\| ") + row.count(" \\|") - row.count(" \\| "), row


def test_readme_lists_every_bad_input():
    """README.md's ``## Bad input`` section must hold every case's message (as markdown_table
    writes it): regenerate the section with
    ``python -c "import tests.test_bad_inputs as t; print(t.markdown_table())"``."""
    readme = (REPO / "README.md").read_text()
    assert "## Bad input" in readme
    section = readme.split("## Bad input", 1)[1].split("\n## ", 1)[0]
    missing = [c.id for c in CASES if _code(_shown_message(c)) not in section]
    assert not missing, f"README.md's Bad input section lacks the messages of {missing}"
