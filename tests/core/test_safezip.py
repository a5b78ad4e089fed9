"""fjedr.core.safezip: archives and referenced paths are checked before anything is unpacked or read.

Regression tests of issue 11: an .ssp member ``../../tmp/x`` handed to
``fjedr.fmi.external.run_libcosim`` was written outside the unpack folder with no error; a 4 MB
zip bomb unpacked to 2 GB; a plant file or an SSD binding could point the URDF anywhere.
"""
from __future__ import annotations

import os
import stat
import zipfile
from pathlib import Path

import pytest

from fjedr.core import safezip
from fjedr.core.limits import LimitError
from fjedr.core.params import MODELS_DIR, ParamError, load_plant
from fjedr.core.safezip import ArchiveError, check_archive, extract, inside, read_member, relative_name
from fjedr.fmi.ssp import read_ssd, shipped_ssd

SSD = shipped_ssd("single_link_rig").read_bytes()


def make_zip(path: Path, members: dict[str, bytes], symlinks: tuple[str, ...] = ()) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
        for name in symlinks:
            info = zipfile.ZipInfo(name)
            info.create_system = 3
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            z.writestr(info, "/etc/passwd")
    return path


@pytest.mark.parametrize("name", ["../../tmp/x", "a/../../x", "/abs/x", "\\\\host\\share\\x", "C:x", "..\\x",
                                  "", "a/\x00b"])
def test_escaping_names_are_refused(name):
    with pytest.raises(ArchiveError):
        relative_name(name, "test.zip")


@pytest.mark.parametrize("name, rel", [("a/b.txt", "a/b.txt"), ("a/./b/../c", "a/c"), ("a\\b", "a/b")])
def test_safe_names_are_normalised(name, rel):
    assert str(relative_name(name, "test.zip")) == rel


def test_zip_slip_member_is_refused_before_libcosim_sees_the_archive(tmp_path):
    from fjedr.fmi.external import run_libcosim

    work = tmp_path / "work"
    work.mkdir()
    ssp = make_zip(work / "loop.ssp", {"SystemStructure.ssd": SSD, "../escaped.txt": b"x"})
    with pytest.raises(ArchiveError, match=r"\.\./escaped\.txt.*leaves"):
        run_libcosim(ssp, stop_time=0.1, step=0.01)
    assert not (tmp_path / "escaped.txt").exists()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["loop.ssp", "work"]


def test_symlink_and_duplicate_members_are_refused(tmp_path):
    with pytest.raises(ArchiveError, match="symbolic link"):
        check_archive(make_zip(tmp_path / "l.zip", {"a": b"1"}, symlinks=("link",)))
    dup = tmp_path / "d.zip"
    with pytest.warns(UserWarning):  # zipfile itself warns about the duplicate name
        make_zip(dup, {"a": b"1"})
        with zipfile.ZipFile(dup, "a") as z:
            z.writestr("a", b"2")
    with pytest.raises(ArchiveError, match="twice"):
        check_archive(dup)


def test_member_count_and_unpacked_size_limits(tmp_path, monkeypatch):
    monkeypatch.setattr(safezip, "MAX_ARCHIVE_MEMBERS", 5)
    many = make_zip(tmp_path / "many.zip", {f"m{i}": b"" for i in range(6)})
    with pytest.raises(LimitError, match="members = 6: exceeds the limit of 5"):
        check_archive(many)
    monkeypatch.setattr(safezip, "MAX_UNPACKED_BYTES", 1 << 20)
    bomb = make_zip(tmp_path / "bomb.ssp", {"SystemStructure.ssd": SSD, "resources/zeros.fmu": bytes(8 << 20)})
    assert bomb.stat().st_size < 100_000  # 8 MB of zeros deflate to a few kB: a small zip bomb
    with pytest.raises(LimitError, match="zip bomb"):
        extract(bomb, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(LimitError):
        read_ssd(bomb)  # the SSD reader checks the whole archive first


def test_extract_and_read_member_of_a_good_archive(tmp_path):
    z = make_zip(tmp_path / "good.zip", {"a/b.txt": b"hello", "c": b"x" * 100})
    out = extract(z, tmp_path / "out")
    assert (out / "a" / "b.txt").read_bytes() == b"hello" and (out / "c").stat().st_size == 100
    assert read_member(z, "a/b.txt") == b"hello"
    with pytest.raises(LimitError):
        read_member(z, "c", limit=10)
    with pytest.raises(KeyError):
        read_member(z, "nope")


def test_not_a_zip_or_not_a_file(tmp_path):
    (tmp_path / "x.fmu").write_bytes(b"not a zip")
    with pytest.raises(ArchiveError, match="not a readable zip"):
        check_archive(tmp_path / "x.fmu")
    with pytest.raises(ArchiveError, match="not a regular file"):
        check_archive(tmp_path)


def test_inside_follows_symlinks(tmp_path):
    base = tmp_path / "models"
    base.mkdir()
    (tmp_path / "secret.urdf").write_text("<robot/>")
    os.symlink(tmp_path / "secret.urdf", base / "link.urdf")
    with pytest.raises(ArchiveError, match="outside its folder"):
        inside(base, "link.urdf", "plant.toml", "rigid.urdf")
    assert inside(base, "sub/../x.urdf", "plant.toml", "rigid.urdf") == (base / "x.urdf").resolve()


@pytest.mark.parametrize("urdf, rule", [("/etc/passwd", "absolute"), ("../arm3.urdf", "'..'"),
                                        ("link.urdf", "outside its folder")])
def test_plant_urdf_must_stay_in_the_plant_files_folder(urdf, rule, tmp_path):
    (tmp_path / "arm3.urdf").write_bytes((MODELS_DIR / "arm3.urdf").read_bytes())
    sub = tmp_path / "plants"
    sub.mkdir()
    os.symlink(tmp_path / "arm3.urdf", sub / "link.urdf")
    text = (MODELS_DIR / "arm3.toml").read_text().replace('urdf = "arm3.urdf"', f'urdf = "{urdf}"')
    (sub / "arm.toml").write_text(text)
    with pytest.raises(ParamError, match=rf"rigid\.urdf = '{urdf}'.*{rule}"):
        load_plant(sub / "arm.toml")


def _ssd_with(tmp_path, old: str, new: str) -> Path:
    text = shipped_ssd("arm3").read_text()
    assert old in text
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("value", ["/etc/passwd", "../../../../etc/passwd"])
def test_ssd_file_parameter_binding_is_restricted(value, tmp_path):
    binding = (f'<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet '
               f'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="p">'
               f'<ssv:Parameters><ssv:Parameter name="rigid.urdf"><ssv:String value="{value}"/></ssv:Parameter>'
               f'</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
               f'</ssd:ParameterBindings></ssd:Component>')
    text = shipped_ssd("arm3").read_text()
    last = text.rindex("</ssd:Component>")
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text[:last] + binding + text[last + len("</ssd:Component>"):])
    with pytest.raises(ArchiveError, match=r"plant\.rigid\.urdf"):
        read_ssd(p)


def test_ssd_component_source_must_stay_inside(tmp_path):
    p = _ssd_with(tmp_path, 'source="resources/fjedr_plant_arm3.fmu"', 'source="../../elsewhere/plant.fmu"')
    with pytest.raises(ArchiveError, match="component plant: source"):
        read_ssd(p)


def test_ssd_file_size_limit_and_devices(tmp_path, monkeypatch):
    import fjedr.fmi.ssd as ssp  # the SSD reader and its size limit

    monkeypatch.setattr(ssp, "MAX_SSD_BYTES", 100)
    with pytest.raises(ssp.SspError, match="larger than 100 bytes"):
        read_ssd(shipped_ssd("arm3"))
    with pytest.raises(ssp.SspError, match="not a regular file"):
        read_ssd("/dev/zero")


@pytest.mark.parametrize("names", [["a/a", "a"], ["a", "a/"], ["a", "a/b"]])
def test_a_name_that_is_both_file_and_folder_is_refused(names, tmp_path):
    """Found by the fuzz suite: these ended in IsADirectoryError / FileExistsError while unpacking."""
    z = make_zip(tmp_path / "clash.zip", {n: b"" for n in names})
    with pytest.raises(ArchiveError, match="both a file and a folder"):
        extract(z, tmp_path / "out")
