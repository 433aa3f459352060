"""Gains, the controller: YAML section and the tuning procedure (controllers/gains.py)."""

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import TABLE1_MASSES
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.controllers import (
    CONTROLLERS,
    ControllerSettings,
    IPIDGains,
    NRICGains,
    choi_gains,
    closed_loop_poles,
    make_controller,
)
from pantograph_control.core.controllers.gains import (
    DEFAULT_NOMINAL_POLE_RAD_S,
    HOME_EFFECTIVE_MASS_KG,
)
from pantograph_control.core.dynamics import NominalModel

HOME_P = (0.1487, 0.0031, 0.0)  # trajectories' home pose, Table 2's start


# ---------------------------------------------------------------- tuning
@pytest.mark.parametrize("p, w", [(150.0, 25.0), (80.0, 10.0), (300.0, 40.0)])
def test_choi_gains_place_the_closed_loop_poles(p, w):
    """Roots of m s^3 + Kd s^2 + Kd Kp s + Kd Ki are -p, -w, -w on every axis."""
    masses = (190.6, 125.1, 87.4)
    gains = choi_gains(masses, p, w, gamma=0.05)
    for i, m in enumerate(masses):
        Kd = gains.K[i] + 1.0 / gains.gamma**2
        poles = np.sort_complex(closed_loop_poles(m, Kd, gains.Kp[i], gains.Ki[i]))
        # A double root is ill-conditioned (error ~ sqrt(eps) relative): compare the polynomial.
        np.testing.assert_allclose(np.poly(poles), np.poly([-p, -w, -w]), rtol=1e-9)
        np.testing.assert_allclose(poles[0].real, -p, rtol=1e-6)
        assert gains.Kp[i] ** 2 > 2.0 * gains.Ki[i]


def test_choi_gains_closed_form_values():
    gains = choi_gains((100.0, 100.0, 100.0), 150.0, 25.0, gamma=0.05)
    assert gains.Kp == pytest.approx((25.0 * 325.0 / 200.0,) * 3)
    assert gains.Ki == pytest.approx((150.0 * 625.0 / 200.0,) * 3)
    assert gains.K == pytest.approx((100.0 * 200.0 - 400.0,) * 3)


def test_choi_gains_nric_internal_loop_is_critically_damped():
    gains = choi_gains(nominal_pole_rad_s=30.0, key="controller.nric")
    assert isinstance(gains, NRICGains)
    for k1, k2 in zip(gains.k1, gains.k2):
        np.testing.assert_allclose(np.roots([1.0, k1, k2]), [-30.0, -30.0], rtol=1e-6)


def test_choi_gains_rejects_gamma_that_leaves_no_K():
    with pytest.raises(ConfigError, match=r"gamma.*Kd\[z\]"):
        choi_gains((190.6, 125.1, 87.4), 150.0, 25.0, gamma=0.0065)  # 1/gamma^2 = 23669 N s/m > Kd[z] = 17480


def test_home_masses_are_the_nominal_plant_diagonal():
    M = NominalModel(TABLE1_MASSES).mass_matrix(HOME_P)
    np.testing.assert_allclose(np.diag(M), HOME_EFFECTIVE_MASS_KG, atol=0.06)


def test_defaults_and_yaml_follow_the_one_procedure():
    """Code defaults, YAML and choi_gains() agree, for all three controllers."""
    expected = choi_gains()
    nric = choi_gains(nominal_pole_rad_s=DEFAULT_NOMINAL_POLE_RAD_S)
    from_yaml = ControllerSettings.from_mapping(read_parameter_file("config/pantograph.yaml")["controller"])
    for settings in (ControllerSettings(), from_yaml):
        for name in ("ipid", "ffopid"):
            g = settings.gains(name)
            assert g.K == pytest.approx(expected.K, rel=1e-12)
            assert g.Kp == pytest.approx(expected.Kp) and g.Ki == pytest.approx(expected.Ki)
            assert g.gamma == expected.gamma
        assert settings.nric.k1 == pytest.approx(nric.k1) and settings.nric.k2 == pytest.approx(nric.k2)
        assert settings.nric.K == pytest.approx(expected.K, rel=1e-12)


# ------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "key, value, pattern",
    [
        ("K", [1.0, -2.0, 3.0], r"controller\.ffopid\.K\[y\] must be > 0, got -2\.0"),
        ("Kp", [40.0, 0.0, 40.0], r"controller\.ffopid\.Kp\[y\] must be > 0"),
        ("Ki", [400.0, 400.0, 900.0], r"controller\.ffopid\.Ki\[z\] = 900\.0 violates .*Kp\^2 > 2 Ki.*< 800"),
        ("Kp", [40.0, 40.0], r"controller\.ffopid\.Kp must have 3 entries"),
        ("gamma", 0.0, r"controller\.ffopid\.gamma must be > 0"),
        ("integral_limit_N", -1.0, r"controller\.ffopid\.integral_limit_N must be >= 0"),
        ("K", "big", r"controller\.ffopid\.K must be a list of 3"),
    ],
)
def test_invalid_gains_name_key_axis_and_value(key, value, pattern):
    mapping = {"K": [1.0, 1.0, 1.0], "Kp": [40.0, 40.0, 40.0], "Ki": [400.0, 400.0, 400.0]}
    mapping[key] = value
    with pytest.raises(ConfigError, match=pattern):
        ControllerSettings.from_mapping({"ffopid": mapping})


def test_nric_gains_need_positive_k1_k2():
    with pytest.raises(ConfigError, match=r"controller\.nric\.k2\[x\] must be > 0"):
        ControllerSettings.from_mapping({"nric": {"k2": [0.0, 1.0, 1.0]}})
    with pytest.raises(ConfigError, match=r"unknown key.*'k1'.*controller\.ffopid"):
        ControllerSettings.from_mapping({"ffopid": {"k1": [1.0, 1.0, 1.0]}})


def test_unknown_keys_and_type_are_rejected():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['gains'\] in section 'controller'"):
        ControllerSettings.from_mapping({"gains": {}})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['Kd'\] in section 'controller\.ipid'"):
        ControllerSettings.from_mapping({"ipid": {"Kd": [1.0, 1.0, 1.0]}})
    with pytest.raises(ConfigError, match=r"controller\.type must be one of \['ipid', 'ffopid', 'nric'\]"):
        ControllerSettings.from_mapping({"type": "pid"})


def test_mapping_round_trip():
    settings = ControllerSettings.from_mapping({"type": "nric", "nric": {"k1": [10.0, 20.0, 30.0]}})
    assert ControllerSettings.from_mapping(settings.to_mapping()) == settings


def test_settings_hold_one_section_per_registered_controller():
    settings = ControllerSettings(type="nric", nric=NRICGains(k1=(10.0,) * 3, key="controller.nric"))
    assert list(settings.sections) == list(CONTROLLERS) == ["ipid", "ffopid", "nric"]
    assert settings.nric.k1 == (10.0,) * 3 and settings.ipid == IPIDGains()  # the rest: defaults
    with pytest.raises(ConfigError, match=r"controller\.nric must be NRICGains, got IPIDGains"):
        ControllerSettings(nric=IPIDGains())
    with pytest.raises(ConfigError, match=r"unknown controller section\(s\) \['pid'\]"):
        ControllerSettings(pid=IPIDGains())
    with pytest.raises(AttributeError):
        settings.type = "ipid"


def test_from_poles_is_choi_gains_per_controller():
    """The tuning asks each gains class for its gains from the poles: NRIC adds k1 = 2w, k2 = w^2."""
    ipid = IPIDGains.from_poles((100.0, 60.0, 40.0), 250.0, 40.0, 0.05, key="controller.ffopid")
    assert ipid == choi_gains((100.0, 60.0, 40.0), 250.0, 40.0, 0.05) and type(ipid) is IPIDGains
    nric = NRICGains.from_poles((100.0, 60.0, 40.0), 250.0, 40.0, 0.05)
    assert nric.K == ipid.K and nric.k1 == (80.0,) * 3 and nric.k2 == (1600.0,) * 3
    assert nric == choi_gains((100.0, 60.0, 40.0), 250.0, 40.0, 0.05, nominal_pole_rad_s=40.0)
    assert nric.key == "controller.nric" and "from_poles" in vars(NRICGains)  # the override docs/architecture.md cites


# ------------------------------------------------- NRIC discrete stability
def _internal_loop_matrix(T, k1, k2):
    """e_DN loop of the ZOH-exact internal model: x = (e, edot), a = -k1 edot - k2 e."""
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[0.5 * T * T], [T]])
    return F + G @ np.array([[-k2, -k1]])


@pytest.mark.parametrize(
    "k1, k2",
    [(50.0, 625.0), (1900.0, 1000.0), (2100.0, 1000.0), (100.0, 190000.0), (100.0, 210000.0), (1.0, 1.0)],
)
def test_nric_rate_condition_matches_the_eigenvalues(k1, k2):
    rate = 1000.0
    gains = NRICGains(k1=(k1,) * 3, k2=(k2,) * 3)
    stable = np.max(np.abs(np.linalg.eigvals(_internal_loop_matrix(1.0 / rate, k1, k2)))) < 1.0
    if stable:
        gains.check_rate(rate)
    else:
        with pytest.raises(ConfigError, match=r"controller\.nric\.k[12]\[x\].*unstable at 1000\.0 Hz"):
            gains.check_rate(rate)


def test_make_controller_checks_name_plant_and_rate():
    settings = ControllerSettings()
    with pytest.raises(ConfigError, match=r"unknown controller 'pid'; valid names are \['ipid', 'ffopid', 'nric'\]"):
        make_controller("pid", settings, None, 1000.0, 1500.0)
    with pytest.raises(ConfigError, match=r"'ffopid' needs a nominal model"):
        make_controller("ffopid", settings, None, 1000.0, 1500.0)
    fast = ControllerSettings(nric=NRICGains(k1=(300.0,) * 3))
    with pytest.raises(ConfigError, match=r"controller\.nric\.k1\[x\] = 300\.0.*at 100\.0 Hz"):
        make_controller("nric", fast, NominalModel(TABLE1_MASSES), 100.0, 1500.0)
    assert make_controller(None, settings, NominalModel(TABLE1_MASSES), 1000.0, 1500.0).name == "ffopid"
    assert make_controller("ipid", settings, None, 1000.0, 1500.0).name == "ipid"
    assert {make_controller(n, settings, NominalModel(TABLE1_MASSES), 1000.0, 1500.0).name for n in CONTROLLERS} == set(CONTROLLERS)


def test_gains_type_is_checked_at_run_time():
    ctrl = make_controller("nric", ControllerSettings(), NominalModel(TABLE1_MASSES), 1000.0, 1500.0)
    with pytest.raises(ConfigError, match="nric needs NRICGains"):
        ctrl.set_gains(IPIDGains())
