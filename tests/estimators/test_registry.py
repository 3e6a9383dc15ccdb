"""The estimator registry: names, run-time registration, entry-point plugins."""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import estimators
from estimators import Estimator, PluginWarning
from estimators.exact import ExactEstimator

BUILTINS = ("abm4", "casadi", "euler", "exact", "rk4", "scipy")


# -- names and lookup ----------------------------------------------------------------


def test_builtins_are_registered():
    assert set(BUILTINS) <= set(estimators.names())
    assert estimators.names() == sorted(estimators.names())


def test_unknown_name_raises_and_lists_valid_names():
    with pytest.raises(ValueError, match="no-such-estimator") as info:
        estimators.create("no-such-estimator")
    message = str(info.value)
    for name in BUILTINS:
        assert name in message
    with pytest.raises(ValueError, match="exact"):
        estimators.get("no-such-estimator")


def test_create_passes_options():
    est = estimators.create("exact", Dx=0.2, Cx=-0.03, Cy=0.04, f=1.5)
    assert (est.geometry.Dx, est.geometry.Cx, est.geometry.Cy, est.f) == (0.2, -0.03, 0.04, 1.5)
    with pytest.raises(ValueError, match=r"\bf\b"):
        estimators.create("exact", f=0.0)
    with pytest.raises(ValueError, match="rtol"):
        estimators.create("casadi", rtol=1e-3)


def test_create_instance_returns_it():
    est = ExactEstimator()
    assert estimators.create(est) is est
    with pytest.raises(ValueError, match="options"):
        estimators.create(est, Dx=0.3)


def test_builtins_are_imported_lazily():
    """Looking names up, or creating "exact", imports neither CasADi nor scipy's integrators."""
    code = textwrap.dedent(
        """
        import sys, estimators
        estimators.names()
        estimators.create("exact")
        assert "casadi" not in sys.modules, "casadi"
        assert "scipy.integrate" not in sys.modules, "scipy.integrate"
        estimators.create("casadi").propagate([0.1, 0.2, 2.0], [0.1, 0.2, 0.3], 0.0, 0.05)
        assert "casadi" in sys.modules
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


# -- run-time registration -----------------------------------------------------------


class FrozenEstimator(Estimator):
    """Test double: the landmark does not move (the estimator a camera-less robot would use)."""

    name = "test-frozen"
    order = None
    exact = False
    batched = True

    def _propagate(self, psi, qdot, theta, dt):
        return psi.copy()


@pytest.fixture
def scratch_names():
    """Names registered by a test; unregistered afterwards, whatever happened."""
    names = []
    yield names
    for name in names:
        if name in estimators.names():
            estimators.unregister(name)


def test_register_an_estimator_subclass(scratch_names):
    scratch_names.append("test-frozen")
    estimators.register("test-frozen", FrozenEstimator)
    assert "test-frozen" in estimators.names()
    est = estimators.create("test-frozen", Dx=0.3)
    assert isinstance(est, FrozenEstimator) and est.geometry.Dx == 0.3
    psi = np.array([0.1, 0.2, 2.0])
    np.testing.assert_array_equal(est.propagate(psi, np.array([0.5, 0.0, 0.0]), 0.0, 0.05), psi)
    # the base class checks the inputs for it
    with pytest.raises(ValueError, match=r"\bdt\b"):
        est.propagate(psi, np.zeros(3), 0.0, -1.0)


def test_register_a_factory_function_and_duplicates(scratch_names):
    scratch_names.append("test-exact-factory")
    calls = []

    def factory(**options):
        calls.append(options)
        return ExactEstimator(**options)

    estimators.register("test-exact-factory", factory)
    est = estimators.create("test-exact-factory", Dx=0.25)
    assert isinstance(est, ExactEstimator) and est.geometry.Dx == 0.25
    assert calls == [{"Dx": 0.25}]
    with pytest.raises(ValueError, match="already registered"):
        estimators.register("test-exact-factory", FrozenEstimator)
    assert isinstance(estimators.create("test-exact-factory"), ExactEstimator)  # unchanged
    estimators.register("test-exact-factory", FrozenEstimator, overwrite=True)
    assert isinstance(estimators.create("test-exact-factory"), FrozenEstimator)
    # a built-in cannot be replaced by accident either
    with pytest.raises(ValueError, match="already registered"):
        estimators.register("exact", FrozenEstimator)
    estimators.unregister("test-exact-factory")
    assert "test-exact-factory" not in estimators.names()
    with pytest.raises(ValueError, match="valid names"):
        estimators.create("test-exact-factory")
    with pytest.raises(KeyError):
        estimators.unregister("test-exact-factory")


def test_a_plain_function_factory_works_everywhere(scratch_names):
    """The registry, not the caller, knows what a name declares: a function factory runs a closed loop."""
    from experiments.sim import closed_loop, estimator_setup, scenario

    scratch_names += ["test-filter-factory", "test-declared"]

    def filter_factory(**options):
        return estimators.get("ekf")(**options)

    estimators.register("test-filter-factory", filter_factory,
                        properties={"provides_covariance": True, "learns_depth": True, "flow": "exact"})
    spec = estimators.spec("test-filter-factory")
    assert spec.factory is filter_factory and spec.name == "test-filter-factory"
    caps = spec.capabilities
    assert caps.provides_covariance and caps.learns_depth and caps.flow == "exact" and not caps.exact
    # run-time use reads the spec: filter tuning and the depth guess reach the function's options
    sc = scenario.with_fields(scenario.load("exp-like"), depth="ekf", depth_guess=1.5, max_steps=3)
    est = estimator_setup.create_estimator(sc, "test-filter-factory")
    assert est.depth_guess == 1.5 and est.feature_noise_px == sc.camera.feature_noise_px
    assert closed_loop.run(sc, "test-filter-factory").steps == 3

    # properties declared at registration win, and the rest take the base class's defaults
    estimators.register("test-declared", lambda **o: FrozenEstimator(**o), properties={"baseline": True})
    props = estimators.spec("test-declared").properties
    assert props["baseline"] is True and props["name"] == "test-declared" and props["order"] is None
    assert props["provides_covariance"] is False
    with pytest.raises(ValueError, match="properties"):
        estimators.register("test-bad-props", FrozenEstimator, properties=["baseline"])


def test_spec_of_a_plain_function_never_calls_it(scratch_names):
    """spec() reads what a factory declares; a function that declares nothing is a TypeError saying how to
    declare it, not a call (a factory may be costly, or need options)."""
    scratch_names += ["test-not-an-estimator", "test-attr-declared"]

    def refuses(**options):
        raise AssertionError("spec() called the factory")

    estimators.register("test-not-an-estimator", refuses)
    with pytest.raises(TypeError, match=r"'test-not-an-estimator'.*properties=\{\.\.\.\}"):
        estimators.spec("test-not-an-estimator")
    refuses.properties = {"order": 2}  # a function attribute declares them too (an entry point's function)
    estimators.register("test-attr-declared", refuses)
    caps = estimators.spec("test-attr-declared").capabilities
    assert caps.order == 2 and not caps.exact and caps.batched
    assert estimators.declared_properties("test-attr-declared")["name"] == "test-attr-declared"


@pytest.mark.parametrize("bad", [None, 3, 1.5, ["exact"]])
def test_create_refuses_what_is_neither_name_class_nor_estimator(bad):
    with pytest.raises(TypeError, match="registered name"):
        estimators.create(bad)


def test_create_takes_a_class():
    est = estimators.create(FrozenEstimator, Dx=0.3)
    assert isinstance(est, FrozenEstimator) and est.geometry.Dx == 0.3
    with pytest.raises(TypeError, match="class"):
        estimators.create(dict)


def test_order_depends_on_the_instances_options():
    """As diffrax's ``order``: scipy's order is its method's (scipy's OdeSolver.order), not a class constant."""
    assert estimators.create("scipy").properties()["order"] == 8  # DOP853
    assert estimators.create("scipy", method="RK45").properties()["order"] == 5
    assert estimators.create("scipy", method="RK23").order_label() == "3"
    assert estimators.create("scipy", method="Radau").order_label() == "adaptive"
    with pytest.raises(ValueError, match="method"):
        estimators.create("scipy", method="NoSuchMethod")


def test_register_a_module_attr_string(scratch_names):
    scratch_names.append("test-rk4-by-string")
    estimators.register("test-rk4-by-string", "estimators.runge_kutta:RK4Estimator")
    est = estimators.create("test-rk4-by-string", substeps=2)
    assert type(est).__name__ == "RK4Estimator" and est.substeps == 2


@pytest.mark.parametrize(
    "name, factory, pattern",
    [("", FrozenEstimator, "name"), (3, FrozenEstimator, "name"), ("x", 42, "factory"), ("x", "no_colon", "factory")],
)
def test_register_rejects_bad_arguments(name, factory, pattern):
    with pytest.raises(ValueError, match=pattern):
        estimators.register(name, factory)
    assert "x" not in estimators.names()


# -- entry-point plugins -------------------------------------------------------------

FAKE_PLUGIN = '''
"""A plugin living outside the repository: the geometric flow as an estimator."""
import robot
from estimators import Estimator


class FakeEstimator(Estimator):
    name = "fake-plugin"
    order = None
    exact = True
    batched = True

    def _propagate(self, psi, qdot, theta, dt):
        return robot.geometric_flow(psi, qdot, theta, dt, self.geometry, self.f)
'''

BROKEN_PLUGIN = 'raise ImportError("this plugin is broken on purpose")\n'


@pytest.fixture
def install_plugin(tmp_path, monkeypatch):
    """install_plugin(module, source, dist, entry_points): a distribution in tmp_path, on sys.path.

    Afterwards tmp_path leaves sys.path and the plugin modules sys.modules, and the
    entry points are read again, so other tests see only what is really installed.
    """
    names_before = estimators.names()
    monkeypatch.syspath_prepend(str(tmp_path))
    modules = []

    def install(module, source, dist, entry_points):
        (tmp_path / f"{module}.py").write_text(source)
        info = tmp_path / f"{dist.replace('-', '_')}-0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
        (info / "entry_points.txt").write_text(
            "[visloss.estimators]\n" + "".join(f"{k} = {v}\n" for k, v in entry_points.items())
        )
        modules.append(module)
        importlib.invalidate_caches()
        estimators.reload_plugins()
        return tmp_path

    yield install
    monkeypatch.undo()
    for module in modules:
        sys.modules.pop(module, None)
    importlib.invalidate_caches()
    estimators.reload_plugins()
    # reload_plugins keeps plugins that were already resolved (see
    # test_reload_plugins_forgets_an_uninstalled_plugin): drop them here so that the
    # rest of the session is unaffected whatever the package does
    for name in ("fake-plugin", "broken-plugin"):
        if name in estimators.names():
            estimators.unregister(name)
    assert estimators.names() == names_before


def test_entry_point_plugin_is_discovered(install_plugin, rng):
    install_plugin(
        "fake_visloss_plugin",
        FAKE_PLUGIN,
        "fake-visloss-plugin",
        {"fake-plugin": "fake_visloss_plugin:FakeEstimator"},
    )
    assert "fake-plugin" in estimators.names()
    est = estimators.create("fake-plugin", Dx=0.2, f=1.5)
    assert type(est).__name__ == "FakeEstimator" and type(est).properties()["name"] == "fake-plugin"
    assert est.geometry.Dx == 0.2 and est.f == 1.5
    # and it works through the shared interface: the geometric flow is the exact flow
    psi, qdot = np.array([0.1, -0.2, 0.3, 0.1, 2.0, 3.0]), np.array([0.3, 0.5, -0.2])
    want = estimators.create("exact", Dx=0.2, f=1.5).propagate(psi, qdot, 0.2, 0.05)
    np.testing.assert_allclose(est.propagate(psi, qdot, 0.2, 0.05), want, rtol=0, atol=1e-12)


def test_plugin_does_not_shadow_a_builtin(install_plugin):
    install_plugin(
        "fake_visloss_plugin",
        FAKE_PLUGIN,
        "fake-visloss-plugin",
        {"exact": "fake_visloss_plugin:FakeEstimator", "fake-plugin": "fake_visloss_plugin:FakeEstimator"},
    )
    assert "fake-plugin" in estimators.names()
    assert type(estimators.create("exact")) is ExactEstimator


def test_broken_plugin_warns_and_is_skipped(install_plugin):
    install_plugin(
        "broken_visloss_plugin",
        BROKEN_PLUGIN,
        "broken-visloss-plugin",
        {"broken-plugin": "broken_visloss_plugin:Broken"},
    )
    with pytest.warns(PluginWarning, match="broken-plugin"):
        with pytest.raises(ValueError, match="unknown estimator 'broken-plugin'"):
            estimators.create("broken-plugin")
    assert "broken-plugin" not in estimators.names()
    # the others are unaffected
    assert type(estimators.create("exact")) is ExactEstimator
    assert set(BUILTINS) <= set(estimators.names())


def test_broken_plugin_next_to_a_good_one(install_plugin):
    install_plugin("broken_visloss_plugin", BROKEN_PLUGIN, "broken-visloss-plugin", {"broken-plugin": "broken_visloss_plugin:Broken"})
    install_plugin("fake_visloss_plugin", FAKE_PLUGIN, "fake-visloss-plugin", {"fake-plugin": "fake_visloss_plugin:FakeEstimator"})
    with pytest.warns(PluginWarning, match="broken-plugin"):
        with pytest.raises(ValueError):
            estimators.create("broken-plugin")
    assert type(estimators.create("fake-plugin")).__name__ == "FakeEstimator"


def test_reload_plugins_forgets_an_uninstalled_plugin(install_plugin, monkeypatch):
    """After a plugin is uninstalled, reload_plugins() must stop listing it, even once used."""
    install_plugin(
        "fake_visloss_plugin",
        FAKE_PLUGIN,
        "fake-visloss-plugin",
        {"fake-plugin": "fake_visloss_plugin:FakeEstimator"},
    )
    estimators.create("fake-plugin")  # resolves the entry point
    monkeypatch.undo()  # "uninstall": its distribution leaves sys.path
    sys.modules.pop("fake_visloss_plugin", None)
    importlib.invalidate_caches()
    estimators.reload_plugins()
    assert "fake-plugin" not in estimators.names()


def test_reload_plugins_without_uninstall_keeps_a_used_plugin(install_plugin):
    install_plugin(
        "fake_visloss_plugin",
        FAKE_PLUGIN,
        "fake-visloss-plugin",
        {"fake-plugin": "fake_visloss_plugin:FakeEstimator"},
    )
    estimators.create("fake-plugin")
    estimators.reload_plugins()
    assert "fake-plugin" in estimators.names()
    assert type(estimators.create("fake-plugin")).__name__ == "FakeEstimator"
