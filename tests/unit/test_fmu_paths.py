"""The FMU path policy: an FMU is native code, so it is loaded only from the profile library (no
``..`` or symbolic link leading out) and the directories an admin allows (``LOADSIM_FMU_DIRS``)."""

import pytest

from loadsim.errors import ConfigError
from loadsim.profiles import FMU_DIRS_ENV, Profile, fmu_path, profiles_dir
from loadsim.runtime.external_load import LoadRefused, open_external
from loadsim.server.settings import Settings
from tests.conftest import REPO
from tests.virtual_loads import fmu_profile

SHIPPED = REPO / "profiles" / "hil" / "spring-damper.fmu"  # `make fmu` builds it


def _load(path):
    return Profile.model_validate(fmu_profile(path)).virtual_load


def test_the_library_and_the_allowed_directories_are_accepted(tmp_path, monkeypatch):
    assert fmu_path("hil/spring-damper.fmu") == SHIPPED.resolve()  # relative to the library
    assert fmu_path(str(SHIPPED)) == SHIPPED.resolve()
    monkeypatch.setenv(FMU_DIRS_ENV, f" {tmp_path / 'a'} , {tmp_path / 'b'}")
    assert fmu_path(str(tmp_path / "b" / "x.fmu")) == (tmp_path / "b" / "x.fmu").resolve()


@pytest.mark.parametrize("escape", ["../../x.fmu", "hil/../../outside.fmu", "/bin/sh"])
def test_a_path_that_leads_out_is_refused_before_anything_is_read(tmp_path, monkeypatch, escape):
    monkeypatch.setenv(FMU_DIRS_ENV, str(tmp_path))
    with pytest.raises(LoadRefused) as refused:
        open_external(_load(escape), 0.001)
    assert refused.value.field == ("path",)
    assert "outside the directories FMUs may be loaded from" in refused.value.reason and FMU_DIRS_ENV in refused.value.reason


def test_a_symbolic_link_out_of_an_allowed_directory_is_refused(tmp_path, monkeypatch):
    allowed, elsewhere = tmp_path / "allowed", tmp_path / "elsewhere"
    allowed.mkdir()
    elsewhere.mkdir()
    (elsewhere / "evil.fmu").write_bytes(SHIPPED.read_bytes())
    (allowed / "looks-fine.fmu").symlink_to(elsewhere / "evil.fmu")
    monkeypatch.setenv(FMU_DIRS_ENV, str(allowed))
    with pytest.raises(LoadRefused, match="outside the directories"):
        open_external(_load(allowed / "looks-fine.fmu"), 0.001, measure=False)
    monkeypatch.setenv(FMU_DIRS_ENV, "")
    with pytest.raises(LoadRefused, match="outside the directories"):
        fmu_path_in_library = profiles_dir() / "hil" / "spring-damper.fmu"
        open_external(_load(fmu_path_in_library.parent / ".." / ".." / "tests" / "x.fmu"), 0.001)


def test_the_shipped_fmu_profile_loads_with_no_directory_allowed(monkeypatch):
    monkeypatch.delenv(FMU_DIRS_ENV, raising=False)
    external = open_external(_load("hil/spring-damper.fmu"), 0.001, measure=False)
    try:
        assert external.info()["fmu"] == "spring_damper"
    finally:
        external.close()


def test_the_setting_takes_absolute_directories_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(FMU_DIRS_ENV, raising=False)
    settings = Settings.from_environment(data_dir=tmp_path / "data", fmu_dirs=f"{tmp_path},{REPO}")
    assert settings.fmu_dirs == [str(tmp_path), str(REPO)]
    settings.export_fmu_dirs()
    try:
        assert fmu_path(str(tmp_path / "x.fmu")) == (tmp_path / "x.fmu").resolve()
    finally:
        monkeypatch.delenv(FMU_DIRS_ENV)
    for bad in ("relative/dir", str(tmp_path / "absent")):
        with pytest.raises(ConfigError, match=r"--fmu-dirs=.*is not an absolute path of a directory"):
            Settings.from_environment(data_dir=tmp_path / "data", fmu_dirs=bad)
