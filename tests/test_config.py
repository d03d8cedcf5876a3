"""config.py: TOML in, frozen validated dataclasses out; --set overrides; errors name keys."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from playmap.config import (
    STRING_PRESETS,
    SimConfig,
    apply_overrides,
    load_config,
    load_sweep_config,
    parse_set,
    sweep_from_mapping,
)
from playmap.errors import InputError

SWEEP = """
[gesture]
bow_speed_m_s = 0.1
duration_s = 0.2

[grid.force]
start = 0.01
stop = 10.0
num = 4
spacing = "log"

[grid.beta]
values = [0.05, 0.1]
"""


@pytest.fixture
def sweep_file(tmp_path: Path) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


def test_log_and_value_axes(sweep_file: Path) -> None:
    cfg = load_sweep_config(sweep_file)
    assert [a.name for a in cfg.axes] == ["force", "beta"]
    assert [a.path for a in cfg.axes] == ["gesture.force_n", "gesture.beta"]
    force = cfg.axes[0].values
    assert force[0] == pytest.approx(0.01) and force[-1] == pytest.approx(10.0)
    ratios = [b / a for a, b in itertools.pairwise(force)]
    assert all(r == pytest.approx(10.0) for r in ratios)  # log spacing: constant ratio
    assert cfg.shape == (4, 2)


def test_linear_axis_has_constant_step() -> None:
    cfg = sweep_from_mapping({"grid": {"accel": {"start": 0.5, "stop": 2.0, "num": 4}}})
    vals = cfg.axes[0].values
    assert cfg.axes[0].path == "gesture.accel_m_s2"
    steps = [b - a for a, b in itertools.pairwise(vals)]
    assert all(s == pytest.approx(0.5) for s in steps)


def test_ranged_axes_are_numpys_own_values_to_the_last_bit() -> None:
    import numpy as np

    cfg = sweep_from_mapping(
        {
            "grid": {
                "force": {"start": 0.03, "stop": 3.0, "num": 37, "spacing": "log"},
                "beta": {"start": 0.02, "stop": 0.3, "num": 29},
            }
        }
    )
    # so that ds.sel(force=np.geomspace(...)[k]) finds its cell without method="nearest"
    assert cfg.axes[0].values == tuple(np.geomspace(0.03, 3.0, 37))
    assert cfg.axes[1].values == tuple(np.linspace(0.02, 0.3, 29))


def test_numpy_values_in_a_python_grid_make_the_same_sweep_as_plain_ones() -> None:
    import numpy as np

    plain = sweep_from_mapping(
        {
            "grid": {
                "force": {"values": [0.1, 0.5, 2.0]},
                "beta": {"start": 0.05, "num": 3, "stop": 0.2},
            }
        }
    )
    numpy = sweep_from_mapping(
        {
            "grid": {
                "force": {"values": np.array([0.1, 0.5, 2.0])},
                "beta": {"start": np.float64(0.05), "stop": np.float64(0.2), "num": np.int64(3)},
            }
        }
    )
    assert numpy.axes == plain.axes and numpy.sha256() == plain.sha256()
    assert all(type(v) is float for a in numpy.axes for v in a.values)
    as_tuple = sweep_from_mapping({"grid": {"force": {"values": (np.float32(0.5), 1)}}})
    assert as_tuple.axes[0].values == (0.5, 1.0)
    with pytest.raises(InputError, match=r"grid\.force\.values: must be a non-empty list"):
        sweep_from_mapping({"grid": {"force": {"values": np.ones((2, 2))}}})
    with pytest.raises(InputError, match=r"grid\.force\.num: must be an integer"):
        sweep_from_mapping({"grid": {"force": {"start": 0.1, "stop": 1.0, "num": np.float64(3)}}})


def test_the_placeholder_at_a_swept_path_does_not_enter_the_hash(sweep_file: Path) -> None:
    plain = load_sweep_config(sweep_file)
    # gesture.force_n is swept: its base value is a placeholder no cell uses, so a --set of
    # it resumes the same store; gesture.bow_speed_m_s is not swept, and a --set of it is a
    # different sweep
    assert load_sweep_config(sweep_file, ["gesture.force_n=3.0"]).sha256() == plain.sha256()
    assert load_sweep_config(sweep_file, ["gesture.beta=0.3"]).sha256() == plain.sha256()
    assert load_sweep_config(sweep_file, ["gesture.bow_speed_m_s=0.3"]).sha256() != plain.sha256()
    assert load_sweep_config(sweep_file, ["grid.force.num=5"]).sha256() != plain.sha256()


def test_set_overrides_values_and_grid(sweep_file: Path) -> None:
    cfg = load_sweep_config(
        sweep_file, ["gesture.bow_speed_m_s=0.25", "grid.force.num=3", "friction.law='exponential'"]
    )
    assert cfg.sim.gesture.bow_speed_m_s == 0.25
    assert cfg.shape == (3, 2)
    assert cfg.sim.friction.law == "exponential"
    plain = load_sweep_config(sweep_file)
    assert cfg.sha256() != plain.sha256()


def test_set_switches_an_axis_between_values_and_a_range(sweep_file: Path) -> None:
    # the file gives grid.force as start/stop/num/spacing and grid.beta as values
    cfg = load_sweep_config(sweep_file, ["grid.force.values=[0.1, 0.5]"])
    assert cfg.axes[0].values == (0.1, 0.5)
    with pytest.raises(InputError, match=r"grid\.beta\.num: is required"):
        load_sweep_config(sweep_file, ["grid.beta.start=0.1", "grid.beta.stop=0.2"])
    sets = ["grid.beta.start=0.1", "grid.beta.stop=0.2", "grid.beta.num=2"]
    assert load_sweep_config(sweep_file, sets).axes[1].values == (0.1, 0.2)
    # both forms among the --set strings, or in the file, stay an error
    with pytest.raises(InputError, match=r"^--set: grid\.force: give either values or"):
        load_sweep_config(sweep_file, ["grid.force.values=[0.1]", "grid.force.num=2"])
    sweep_file.write_text(SWEEP.replace("values = [0.05, 0.1]", "values = [0.05]\nnum = 2"))
    with pytest.raises(InputError, match=r"sweep\.toml: grid\.beta: give either values"):
        load_sweep_config(sweep_file, ["grid.beta.values=[0.1]"])


def test_set_dotted_axis_name() -> None:
    data: dict = {}
    apply_overrides(data, ["grid.friction.mu_s.values=[0.6, 0.9]"])
    assert data == {"grid": {"friction.mu_s": {"values": [0.6, 0.9]}}}
    cfg = sweep_from_mapping(data)
    assert cfg.axes[0].path == "friction.mu_s"


def test_a_named_axis_swept_by_its_dotted_path_gets_the_named_axis_name() -> None:
    short = sweep_from_mapping({"grid": {"bow_speed": {"values": [0.1, 0.2]}}})
    dotted = sweep_from_mapping({"grid": {"gesture.bow_speed_m_s": {"values": [0.1, 0.2]}}})
    assert [(a.name, a.path) for a in dotted.axes] == [("bow_speed", "gesture.bow_speed_m_s")]
    assert dotted.sha256() == short.sha256()  # the same store
    data: dict = {"grid": {"force": {"values": [0.5]}}}
    apply_overrides(data, ["grid.gesture.beta.values=[0.1]", "grid.gesture.accel_m_s2.num=1"])
    data["grid"]["gesture.accel_m_s2"].update(start=1.0, stop=1.0)
    assert [a.name for a in sweep_from_mapping(data).axes] == ["force", "beta", "accel"]


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("gesture.beta=0.7", "gesture.beta"),
        ("gesture.nope=1", "gesture.nope"),
        ("grid.force.num=0", "grid.force.num"),
        ("grid.force.spacing='cubic'", "grid.force.spacing"),
        ("grid.colour.values=[1.0]", "grid.colour"),
        ("simulation.early_stop_periods=5", "simulation.early_stop_periods"),
        ("simulation.early_stop_periods=15.5", "simulation.early_stop_periods"),
        ("simulation.early_stop_periods=true", "simulation.early_stop_periods"),
        ("string.rigid_at_dc=1", "--set string.rigid_at_dc=1: must be true or false"),
        ("string.dc_corner_f0=0.01", "--set string.dc_corner_f0=0.01: must be between 0.05 and 4"),
        # 1.5 periods of the cello D: shorter than the classifier's steady window
        ("gesture.duration_s=0.01", "--set gesture.duration_s=0.01: must span at least 10 periods"),
        ("grid.gesture.force_n.values=[1.0]", "grid.gesture.force_n: sweeps gesture.force_n, as"),
    ],
)
def test_errors_name_the_dotted_key(sweep_file: Path, override: str, key: str) -> None:
    with pytest.raises(InputError) as info:
        load_sweep_config(sweep_file, [override])
    assert key in str(info.value)


def test_a_bad_set_value_names_the_set_not_the_file(sweep_file: Path) -> None:
    with pytest.raises(InputError) as info:
        load_sweep_config(sweep_file, ["gesture.bow_speed_m_s=-1"])
    assert str(info.value) == "--set gesture.bow_speed_m_s=-1: must be a finite number > 0"
    with pytest.raises(InputError, match=r"^--set grid\.force\.values=\[-1\]: grid\.force: value"):
        load_sweep_config(sweep_file, ["grid.force.values=[-1]"])
    with pytest.raises(InputError, match=r"^--set gesture\.beta\.x=1: gesture\.beta: must be"):
        load_config(overrides=["gesture.beta.x=1"])
    # a bad value of the file still names the file, a --set of another key or not
    sweep_file.write_text(SWEEP.replace("bow_speed_m_s = 0.1", "bow_speed_m_s = -1"))
    with pytest.raises(InputError, match=r"sweep\.toml: gesture\.bow_speed_m_s: must be"):
        load_sweep_config(sweep_file, ["gesture.beta=0.1"])


def test_an_unknown_table_of_a_sweep_config_lists_grid_and_sweep(sweep_file: Path) -> None:
    known = "known here: effects, friction, gesture, grid, simulation, string, sweep"
    with pytest.raises(InputError, match=f"^--set grd.force.num=3: grd: unknown key; {known}$"):
        load_sweep_config(sweep_file, ["grd.force.num=3"])
    with pytest.raises(InputError, match="known here: effects, friction, gesture, simulation, st"):
        load_config(overrides=["grd.force.num=3"])  # a single run has no grid


def test_an_input_error_is_a_value_error() -> None:
    from playmap.errors import PlaymapError

    with pytest.raises(ValueError, match=r"gesture\.beta=0\.7: must be") as info:
        load_config(overrides=["gesture.beta=0.7"])
    assert isinstance(info.value, InputError) and isinstance(info.value, PlaymapError)


def test_parse_set_reads_toml_values_and_refuses_garbage() -> None:
    assert parse_set("a.b=1") == ("a.b", 1)
    assert parse_set("a=0.5") == ("a", 0.5)
    assert parse_set("a=true") == ("a", True)
    assert parse_set("a=hyperbolic") == ("a", "hyperbolic")
    for bad in ("novalue", "=3"):
        with pytest.raises(InputError, match=r"--set"):
            parse_set(bad)


def test_missing_file_and_bad_toml_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_sweep_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[gesture\n")
    with pytest.raises(InputError, match=r"bad\.toml"):
        load_sweep_config(bad)


def test_sweep_needs_a_grid(tmp_path: Path) -> None:
    path = tmp_path / "nogrid.toml"
    path.write_text("[gesture]\nforce_n = 0.3\n")
    with pytest.raises(InputError, match="grid"):
        load_sweep_config(path)
    assert load_config(path).gesture.force_n == 0.3


def test_to_toml_round_trips_with_the_same_hash(tmp_path: Path, sweep_file: Path) -> None:
    cfg = load_sweep_config(sweep_file, ["friction.mu_s=0.9"])
    again = tmp_path / "again.toml"
    again.write_text(cfg.to_toml())
    back = load_sweep_config(again)
    assert back.sha256() == cfg.sha256()
    assert back.sim == cfg.sim
    sim = SimConfig()
    assert load_config_text(tmp_path, sim.to_toml()) == sim


def load_config_text(tmp_path: Path, text: str) -> SimConfig:
    path = tmp_path / "sim.toml"
    path.write_text(text)
    return load_config(path)


def test_replace_path_validates() -> None:
    sim = SimConfig()
    assert sim.replace_path("gesture.force_n", 2.0).gesture.force_n == 2.0
    with pytest.raises(InputError, match=r"gesture\.force_n"):
        sim.replace_path("gesture.force_n", -1.0)
    with pytest.raises(InputError):
        sim.replace_path("gesture.force_n", math.nan)


@pytest.mark.parametrize("preset", sorted(STRING_PRESETS))
def test_every_string_preset_works_on_its_defaults(preset: str) -> None:
    """A preset alone is a valid, passive model that plays: the loss rises with frequency
    (L0, L2 >= 0) and a step-start run in the middle of the Schelleng wedge is Helmholtz."""
    from playmap.classify import classify_run
    from playmap.schema import Regime
    from playmap.simulate import simulate

    config = load_config(overrides=[f"string.preset={preset}"])
    l0, l2 = config.string.loss_coefficients()
    assert l0 >= 0.0 and l2 >= 0.0
    # F between Schelleng's limits for beta 0.1 at 0.1 m/s, scaled with the string's Z0
    z0 = config.string.impedance_kg_s
    config = load_config(
        overrides=[
            f"string.preset={preset}",
            f"gesture.force_n={0.8 * z0 / 0.55}",
            "gesture.beta=0.1",
            "gesture.duration_s=0.3",
        ]
    )
    assert classify_run(simulate(config), from_bridge_force=False).regime is Regime.helmholtz


def test_a_q_outside_what_the_loss_model_allows_names_both_bounds() -> None:
    with pytest.raises(InputError) as err:
        load_config(overrides=["string.preset=violin_e", "string.q_ref=120"])
    text = str(err.value)
    assert text.startswith("--set string.q_ref=120: ")
    assert "164.8" in text and "1517" in text  # 500 x 659.3/2000 and 500 x 2000/659.3
    # the bound moves with the string: the cello D accepts 120
    assert load_config(overrides=["string.q_ref=120"]).string.reference_q == 120.0


def test_a_friction_table_file_is_read_beside_the_config_and_becomes_the_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "fr.csv").write_text("0,0.8\n0.05,0.5\n0.5,0.3\n")
    config = folder / "sweep.toml"
    config.write_text(SWEEP + '\n[friction]\nlaw = "tabulated"\ntable_csv = "fr.csv"\n')
    monkeypatch.chdir(tmp_path)  # the path is the config file's, not the working directory's
    cfg = load_sweep_config(config)
    assert cfg.sim.friction.table_dv_m_s == (0.0, 0.05, 0.5)
    assert cfg.sim.friction.table_mu == (0.8, 0.5, 0.3) and cfg.sim.friction.table_csv == ""
    # the hash follows the curve, and the resolved TOML reproduces it without the file
    (folder / "fr.csv").write_text("0,0.8\n0.05,0.45\n0.5,0.3\n")
    assert load_sweep_config(config).sha256() != cfg.sha256()
    (folder / "fr.csv").unlink()
    again = tmp_path / "again.toml"
    again.write_text(cfg.to_toml())
    assert load_sweep_config(again).sha256() == cfg.sha256()
    # a --set path is the user's, relative to the working directory
    (tmp_path / "mine.csv").write_text("0,0.9\n1,0.2\n")
    cfg = load_sweep_config(config, ['friction.table_csv="mine.csv"'])
    assert cfg.sim.friction.table_mu == (0.9, 0.2)
    # the curve given twice (a file and values) is refused, not half ignored
    with pytest.raises(InputError, match="give the curve once"):
        load_sweep_config(again, ['friction.table_csv="mine.csv"'])


def test_an_acceleration_with_a_step_start_is_refused() -> None:
    guettler = Path(__file__).resolve().parents[1] / "configs" / "guettler-cello-d.toml"
    with pytest.raises(InputError, match=r"gesture.accel_m_s2.*a step start has no accel"):
        load_sweep_config(guettler, ['gesture.speed_profile="step"'])
    assert load_config(overrides=['gesture.speed_profile="step"']).gesture.accel_m_s2 is None


@pytest.mark.parametrize(
    ("overrides", "rule"),
    [
        (
            ['friction.law="thermal"', "effects.thermal.enabled=true"],
            "effects.thermal.enabled=true: the",
        ),
        (["friction.thermal.ambient_c=-300"], "ambient_c=-300: must be finite and above absolute"),
        (
            ["effects.torsion.enabled=true", "effects.torsion.q=2"],
            "effects.torsion.q=2: must be >= 3",
        ),
        (
            ["effects.torsion.enabled=true", "effects.torsion.speed_ratio=137"],
            r"speed_ratio=137: too large .* = 2 samples must be >= 3",
        ),
        (
            [
                "effects.bow_hair_compliance.enabled=true",
                "effects.bow_hair_compliance.damping_kg_s=1e-3",
            ],
            r"damping_kg_s=1e-3: too small .* k dt / r = 1.1e\+03 must be <= 10",
        ),
        (
            [
                "effects.bow_hair_compliance.enabled=true",
                "effects.bow_hair_compliance.mass_kg=1e-5",
            ],
            r"mass_kg=1e-5: too light .* >= 0.000156 kg",
        ),
    ],
)
def test_effect_values_the_scheme_cannot_run_are_refused(overrides, rule) -> None:
    """Values each allowed alone that this string and sample rate cannot simulate (an explicit
    hair mass that diverges, a massless hair whose spring outruns the step, a torsional round
    trip under the reader's minimum) are refused before any work, not failed or mislabelled."""
    with pytest.raises(InputError, match=rule):
        load_config(overrides=["simulation.sample_rate_hz=44100", *overrides])
    # each effect at its defaults (the hair with its 4.5 g mass too) is inside every limit
    hair = "effects.bow_hair_compliance"
    for on in (
        ["effects.torsion.enabled=true"],
        [f"{hair}.enabled=true", f"{hair}.mass_kg=4.5e-3"],
    ):
        load_config(overrides=["simulation.sample_rate_hz=44100", *on])


def test_numpy_scalars_are_config_values() -> None:
    import numpy as np

    cfg = load_config()
    assert cfg.replace_path("gesture.force_n", np.float32(1.5)).gesture.force_n == 1.5
    assert (
        cfg.replace_path(
            "simulation.early_stop_periods", np.int64(15)
        ).simulation.early_stop_periods
        == 15
    )


def test_numpy_scalars_build_sections_as_python_numbers_and_bools_are_refused() -> None:
    import dataclasses

    import numpy as np

    from playmap.config import (
        FrictionConfig,
        GestureConfig,
        SimulationConfig,
        StringConfig,
        ThermalParams,
        TorsionEffect,
    )

    gesture = GestureConfig(
        force_n=np.float32(1.2), beta=np.float32(0.0899), bow_speed_m_s=np.float64(0.1)
    )
    assert gesture.force_n == float(np.float32(1.2)) and type(gesture.force_n) is float
    assert type(gesture.beta) is float and type(gesture.bow_speed_m_s) is float
    assert GestureConfig(force_n=np.int64(2)).force_n == 2
    assert type(GestureConfig(force_n=np.int64(2)).force_n) is int
    assert type(StringConfig(f0_hz=np.float32(146.8)).f0_hz) is float
    assert type(TorsionEffect(q=np.int32(45)).q) is int
    periods = SimulationConfig(early_stop_periods=np.int64(15)).early_stop_periods
    assert type(periods) is int
    modes = FrictionConfig(law="thermal", thermal=ThermalParams(diffusion_modes=np.int8(4)))
    assert type(modes.thermal.diffusion_modes) is int
    # the same config, hash and TOML as from Python floats (np.float64 was written to TOML as
    # "np.float64(1.2)")
    plain = dataclasses.replace(load_config(), gesture=GestureConfig(force_n=1.2))
    numpy = dataclasses.replace(load_config(), gesture=GestureConfig(force_n=np.float64(1.2)))
    assert numpy.to_toml() == plain.to_toml() and numpy.sha256() == plain.sha256()
    with pytest.raises(InputError, match=r"^gesture\.force_n: must be a number, got True$"):
        GestureConfig(force_n=True)
    with pytest.raises(InputError, match=r"^gesture\.beta: must be a number, got np\.True_$"):
        GestureConfig(beta=np.bool_(True))
    with pytest.raises(InputError, match=r"^friction\.thermal\.diffusion_modes: must be an in"):
        FrictionConfig(law="thermal", thermal=ThermalParams(diffusion_modes=True))
    with pytest.raises(InputError, match=r"force_n=true: must be a number$"):
        load_config(overrides=["gesture.force_n=true"])  # the TOML route, as before


def test_one_override_string_is_one_override_not_its_letters() -> None:
    # a notebook's overrides="gesture.force_n=1.5" was read letter by letter
    # ("--set: 'g' must look like KEY=VALUE")
    assert load_config(overrides="gesture.force_n=1.5").gesture.force_n == 1.5
    smoke = Path(__file__).resolve().parents[1] / "configs" / "smoke.toml"
    assert len(load_sweep_config(smoke, overrides="grid.force.num=3").axes[0].values) == 3


def test_overrides_as_a_mapping_or_pairs_set_python_values_as_their_strings_would() -> None:
    import numpy as np

    # a mapping failed as "--set: 'gesture.force_n' must look like KEY=VALUE", pairs with
    # "'tuple' object has no attribute 'split'"
    strings = ["gesture.force_n=1.2", 'friction.law="exponential"', "simulation.early_stop=false"]
    by_string = load_config(overrides=strings)
    values = {"gesture.force_n": 1.2, "friction.law": "exponential", "simulation.early_stop": False}
    by_mapping = load_config(overrides=values)
    by_pairs = load_config(overrides=list(values.items()))
    mixed = load_config(overrides=[("gesture.force_n", np.float64(1.2)), *strings[1:]])
    assert by_mapping == by_string and by_pairs == by_string and mixed == by_string
    assert by_mapping.sha256() == by_string.sha256()
    assert load_config(overrides={"gesture.force_n": np.float32(1.5)}).gesture.force_n == 1.5
    smoke = Path(__file__).resolve().parents[1] / "configs" / "smoke.toml"
    sweep = load_sweep_config(smoke, overrides={"grid.force.values": np.array([0.5, 1.0])})
    assert sweep.axes[0].values == (0.5, 1.0)
    # a mapping holds Python values: "1.2" there is a string, refused as a number
    with pytest.raises(InputError, match=r"gesture\.force_n=\"1\.2\": must be a number$"):
        load_config(overrides={"gesture.force_n": "1.2"})
    with pytest.raises(InputError, match=r"^overrides gesture\.force_n: must be a number, bo"):
        load_config(overrides={"gesture.force_n": None})
    with pytest.raises(InputError, match=r"^overrides: each must be a 'KEY=VALUE' string or a"):
        load_config(overrides=[1.2])
    with pytest.raises(InputError, match=r"^overrides: a key must be a dotted name"):
        load_config(overrides={("gesture", "force_n"): 1.2})


def test_a_grid_too_large_is_refused_before_any_axis_is_built(monkeypatch):
    """A typo of num = 1e8 is refused from the declared sizes, not after building 1e8 values
    (30 s and gigabytes)."""
    import playmap.config as config_module

    def never(*args, **kwargs):
        raise AssertionError("an axis was built")

    monkeypatch.setattr(config_module, "_axis_from_table", never)
    grid = {
        "force": {"start": 0.1, "stop": 1.0, "num": 100_000_000},
        "beta": {"values": [0.05, 0.1, 0.15]},
    }
    with pytest.raises(InputError, match="300000000 cells exceeds the limit"):
        config_module.sweep_from_mapping({"grid": grid})
