import pytest

from segctrl.design import default_design, load_design, parse_design
from segctrl.errors import DesignError
from segctrl.params import TransporterParams


def test_default_design_file_equals_builtin():
    assert load_design("designs/default.toml").params == default_design().params == TransporterParams()


@pytest.mark.parametrize("text,match", [
    ("[transporter]\nrider_mas = 3", "did you mean 'rider_mass'"),
    ("[transportr]\n", "did you mean 'transporter'"),
    ("[transporter]\nrider_mass = 'heavy'", r"\[transporter\] rider_mass: expected a number"),
    ("[transporter]\nrider_mass = -3", "rider_mass"),
    ("[transporter", "malformed TOML"),
    ("transporter = 3", "must be a table"),
])
def test_bad_design_text(text, match):
    with pytest.raises(DesignError, match=match):
        parse_design(text, "bad.toml")


def test_error_names_the_file():
    with pytest.raises(DesignError, match=r"bad\.toml"):
        parse_design("[transporter]\ngravity = 0", "bad.toml")


def test_missing_file():
    with pytest.raises(DesignError, match="does not exist"):
        load_design("no/such/file.toml")


def test_name_and_overrides(tmp_path):
    f = tmp_path / "heavy.toml"
    f.write_text("[transporter]\nrider_mass = 90\n")
    d = load_design(f)
    assert d.name == "heavy" and d.params.rider_mass == 90
    assert d.with_params(com_height=0.9).params.com_height == 0.9
    assert d.text.startswith("[transporter]")


def test_shipped_design_by_name_and_a_path_wins(tmp_path, monkeypatch):
    from segctrl.design import shipped_designs

    monkeypatch.chdir(tmp_path)
    assert {"default", "lqr", "mpc_linear", "robust"} <= set(shipped_designs())
    d = load_design("lqr")
    assert d.name == "lqr" and d.section("controller").type == "lqr"
    assert load_design("lqr.toml").text == d.text
    # an existing file of that name is read instead
    (tmp_path / "lqr").write_text("[transporter]\nrider_mass = 90\n")
    assert load_design("lqr").params.rider_mass == 90
    with pytest.raises(DesignError, match=r"'lqrr' does not exist and is not a shipped design \(did you mean 'lqr'"):
        load_design("lqrr")


def test_description_from_key_or_first_comment():
    from segctrl.design import describe_design

    assert describe_design('# first line\n# second\ndescription = "the key"\n') == "the key"
    assert describe_design("# first line\n# second\n[transporter]\n") == "first line"
    assert describe_design("[transporter]\n") == ""


def test_one_copy_of_the_default_design():
    from pathlib import Path

    import segctrl

    pkg = Path(segctrl.__file__).parent
    assert not list(pkg.rglob("*.toml")), "design files live only in the top-level designs/ folder"
    assert default_design().params == TransporterParams()
