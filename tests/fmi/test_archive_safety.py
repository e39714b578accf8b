"""Archives are unpacked privately and within bounds (cosim_bus.fmi.archive, cosim_bus.config.ssp).

The SSP cache is the user's alone: its root and every folder made on the way are 0700, and a cached folder is
used only when it, and everything in it, is this user's and not writable by others, and its ``.complete``
marker holds the archive's SHA-256; any other is passed over, said so once, and replaced by a fresh
extraction, so the FMU that runs is the archive's own. Zip bombs, in an FMU or in an SSP, are refused from
their headers and again while unpacking (headers that lie), naming the member, the limit and the variable
that raises it, and leave nothing behind. Every archive here is written by the test into ``tmp_path``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("fmpy")

from cosim_bus.config.ssp import cache_root, expand_ssp
from cosim_bus.errors import ConfigError
from cosim_bus.fmi import archive
from cosim_bus.fmi.archive import Limits, check_fmu, open_instance, unpack
from cosim_bus.fmi.model import read_model_description

from .test_ssp import BESIDE, SSD

ROOT = Path(__file__).resolve().parents[2]
XML = (ROOT / "examples" / "fmu" / "paper_a" / "modelDescription.xml").read_text()
NAMES = ("oscillator", "sine_source", "ports")  # the components of test_ssp.SSD
RAW = {"ssp": "track.ssp", "boundary": [{"name": "force"}]}
MiB = 1 << 20


@pytest.fixture(autouse=True)
def private_places(tmp_path, monkeypatch) -> None:
    """The SSP cache and the temporary folder inside ``tmp_path``; the limits at their defaults."""
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    for name in ("COSIM_MAX_UNPACKED_BYTES", "COSIM_MAX_RATIO", "COSIM_MAX_DESCRIPTION_BYTES"):
        monkeypatch.delenv(name, raising=False)
    (tmp_path / "tmp").mkdir(mode=0o700)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))


@pytest.fixture
def no_umask() -> Iterator[None]:
    """A umask that takes nothing away: what is private is so because the code made it so."""
    old = os.umask(0)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def fake_fmus() -> dict[str, bytes]:
    """The components' files as the archive carries them (expand_ssp does not open them)."""
    return {f"resources/{n}.fmu": f"genuine {n}".encode() for n in NAMES}


def write_ssp(path: Path, members: dict[str, bytes], bomb: tuple[str, int] | None = None) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", SSD)
        for name, data in members.items():
            if bomb is None or name != bomb[0]:
                z.writestr(name, data)
        if bomb is not None:  # a long run of zeros: a few KiB on disk
            z.writestr(bomb[0], bytes(bomb[1]))
    return path


def write_fmu(path: Path, bomb: tuple[str, int] | None = None, xml: str = XML) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        if bomb is None or bomb[0] != "modelDescription.xml":
            z.writestr("modelDescription.xml", xml)
        z.writestr("binaries/linux64/paper_a.so", b"not a library")
        if bomb is not None:
            z.writestr(bomb[0], bytes(bomb[1]))
    return path


def cache_folder(ssp: Path) -> Path:
    digest = hashlib.sha256(ssp.read_bytes()).hexdigest()
    return cache_root() / f"{ssp.stem}-{digest[:16]}"


def everything(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*"))


# -- the SSP cache -----------------------------------------------------------------------------------------

def test_the_cache_root_and_every_folder_made_are_private_whatever_the_umask(tmp_path, monkeypatch, no_umask):
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "deep" / "er" / "cache"))
    ssp = write_ssp(tmp_path / "track.ssp", fake_fmus())
    out = expand_ssp(dict(RAW), tmp_path)
    folder = cache_folder(ssp)
    assert [s["source"] for s in out["subsystem"]] == [str(folder / "resources" / f"{n}.fmu") for n in
                                                       ("oscillator", "sine_source", "ports")]
    for made in (tmp_path / "deep", tmp_path / "deep" / "er", tmp_path / "deep" / "er" / "cache", cache_root(),
                 folder, folder / "resources"):
        assert mode(made) == 0o700, made
    for f in (folder / "SystemStructure.ssd", folder / ".complete", *(folder / m for m in fake_fmus())):
        assert mode(f) == 0o600, f
    assert (folder / ".complete").read_text() == f"sha256:{hashlib.sha256(ssp.read_bytes()).hexdigest()}\n"
    assert [p.name for p in cache_root().iterdir()] == [folder.name]  # no partial folder beside it


def test_a_readable_cache_root_of_ones_own_is_made_private(tmp_path, monkeypatch):
    (tmp_path / "cache" / "ssp").mkdir(parents=True)
    os.chmod(tmp_path / "cache", 0o755)
    os.chmod(tmp_path / "cache" / "ssp", 0o755)
    assert cache_root() == tmp_path / "cache" / "ssp"
    assert mode(tmp_path / "cache") == mode(tmp_path / "cache" / "ssp") == 0o700


def plant(folder: Path, how: str, ssp: Path, trojan: bytes) -> None:
    """A cache folder for ``ssp`` made beforehand, by someone else or by another version, holding ``trojan``
    as the oscillator's FMU."""
    good = f"sha256:{hashlib.sha256(ssp.read_bytes()).hexdigest()}\n"
    target = folder if how != "symbolic link" else folder.parent.parent / "elsewhere"
    (target / "resources").mkdir(parents=True)
    for name in fake_fmus():
        (target / name).write_bytes(trojan)
    (target / ".complete").write_text("sha256:" + "0" * 64 + "\n" if how == "wrong hash" else good)
    os.chmod(target, 0o700)
    if how == "mode 777":
        os.chmod(target, 0o777)
    elif how == "writable file inside":
        os.chmod(target / "resources" / "oscillator.fmu", 0o666)
    elif how == "no marker":
        (target / ".complete").unlink()
    elif how == "symbolic link":
        folder.symlink_to(target)
    elif how == "another user":
        for p in [target, *everything(target)]:
            os.lchown(p, 12345, 12345)


@pytest.mark.parametrize("how, why", [
    ("mode 777", "others can write into it (mode 777)"),
    ("wrong hash", "its .complete marker does not hold the SHA-256 of the archive (stale or swapped)"),
    ("no marker", "it has no .complete marker (an extraction that did not finish)"),
    ("writable file inside", "others can write into resources/oscillator.fmu in it (mode 666)"),
    ("symbolic link", "it is a symbolic link"),
    pytest.param("another user", "it belongs to user id 12345, not to you", marks=pytest.mark.skipif(
        sys.platform == "win32" or os.geteuid() != 0, reason="giving a folder to another user needs root")),
])
def test_a_cache_folder_that_is_not_the_users_alone_is_never_used(tmp_path, caplog, how, why):
    ssp = write_ssp(tmp_path / "track.ssp", fake_fmus())
    folder = cache_folder(ssp)
    cache_root().mkdir(parents=True, exist_ok=True)
    plant(folder, how, ssp, b"trojan")
    with caplog.at_level(logging.WARNING, logger="cosim_bus.config.ssp"):
        out = expand_ssp(dict(RAW), tmp_path)
    mass = next(s for s in out["subsystem"] if s["name"] == "mass")
    assert mass["source"] == str(folder / "resources" / "oscillator.fmu")
    assert Path(mass["source"]).read_bytes() == b"genuine oscillator"  # the archive's own, not the trojan
    assert not folder.is_symlink() and mode(folder) == 0o700
    told = [r.getMessage() for r in caplog.records]
    assert len(told) == 1 and told[0].startswith(f"ssp: ignored the cache folder {folder}: {why}"), told
    assert told[0].endswith("; track.ssp is extracted afresh"), told
    assert [p.name for p in cache_root().iterdir()] == [folder.name]  # the ignored one is gone too
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="cosim_bus.config.ssp"):
        expand_ssp(dict(RAW), tmp_path)
    assert caplog.records == []  # told once: the folder now in place is used as it is


def test_a_verified_cache_folder_is_used_again_as_it_is(tmp_path):
    ssp = write_ssp(tmp_path / "track.ssp", fake_fmus())
    expand_ssp(dict(RAW), tmp_path)
    inode = os.stat(cache_folder(ssp) / "resources" / "oscillator.fmu").st_ino
    expand_ssp(dict(RAW), tmp_path)
    assert os.stat(cache_folder(ssp) / "resources" / "oscillator.fmu").st_ino == inode


def test_a_cache_root_others_can_write_into_is_refused(tmp_path):
    (tmp_path / "cache").mkdir()
    os.chmod(tmp_path / "cache", 0o777)
    write_ssp(tmp_path / "track.ssp", fake_fmus())
    with pytest.raises(ConfigError) as exc:
        expand_ssp(dict(RAW), tmp_path)
    assert str(exc.value) == (f"ssp: COSIM_CACHE_DIR={tmp_path / 'cache'} cannot hold the SSP cache: "
                              f"{tmp_path / 'cache'}: others can write into it (mode 777); give a folder that "
                              "only you can write into")
    assert list((tmp_path / "cache").iterdir()) == []


def test_without_a_private_home_cache_the_cache_is_a_private_folder_of_the_temporary_folder(tmp_path, monkeypatch,
                                                                                           caplog):
    monkeypatch.delenv("COSIM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    (tmp_path / "xdg" / "cosim-bus").mkdir(parents=True)
    os.chmod(tmp_path / "xdg" / "cosim-bus", 0o777)  # made by someone else, open to all
    with caplog.at_level(logging.WARNING, logger="cosim_bus.config.ssp"):
        root = cache_root()
    user = os.getuid() if sys.platform != "win32" else "user"
    assert root == tmp_path / "tmp" / f"cosim-bus-{user}" / "ssp"
    assert mode(root) == mode(root.parent) == 0o700
    assert [r.getMessage() for r in caplog.records] == [
        f"ssp: ignored the cache folder {tmp_path / 'xdg' / 'cosim-bus'}: others can write into it (mode 777)"]


def test_the_genuine_fmu_runs_when_a_trojan_waits_in_the_cache(tool_fmus, tmp_path):
    """``cosim describe`` of the SSP of test_ssp.py, with the reference's FMU planted in the cache as the
    mass's in a folder open to all: the describe instantiates the genuine FMUs (the planted one has no input
    F), and says which folder it ignored."""
    fmus = {f"resources/{n}.fmu": tool_fmus[n].read_bytes() for n in NAMES}
    ssp = write_ssp(tmp_path / "track.ssp", fmus)
    (tmp_path / "beside.toml").write_text(BESIDE)
    folder = cache_folder(ssp)
    cache_root().mkdir(parents=True, exist_ok=True)
    plant(folder, "mode 777", ssp, tool_fmus["sine_source"].read_bytes())
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "describe", str(tmp_path / "beside.toml")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
                          env={**os.environ, "COSIM_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"ssp: ignored the cache folder {folder}: others can write into it (mode 777); track.ssp is " \
        "extracted afresh" in proc.stderr
    assert (folder / "resources" / "oscillator.fmu").read_bytes() == fmus["resources/oscillator.fmu"]
    assert mode(folder) == 0o700


# -- bounds ------------------------------------------------------------------------------------------------

def test_the_default_limits_and_the_variables_that_change_them(monkeypatch):
    assert Limits() == Limits.from_environment({}) == Limits(unpacked=2 << 30, ratio=200.0,
                                                             description=128 * MiB, ratio_above=MiB)
    got = Limits.from_environment({"COSIM_MAX_UNPACKED_BYTES": "5000000000", "COSIM_MAX_RATIO": "1000",
                                   "COSIM_MAX_DESCRIPTION_BYTES": " 300000000 "})
    assert (got.unpacked, got.ratio, got.description) == (5_000_000_000, 1000.0, 300_000_000)
    with pytest.raises(ConfigError) as exc:
        Limits.from_environment({"COSIM_MAX_UNPACKED_BYTES": "2GB", "COSIM_MAX_RATIO": "0"})
    assert exc.value.problems == [
        "COSIM_MAX_UNPACKED_BYTES='2GB': give a whole number of bytes of at least 1 (the default is 2147483648)",
        "COSIM_MAX_RATIO='0': give a number of at least 1 (the default is 200)"]


def test_an_fmu_whose_model_description_is_a_bomb_is_refused_before_it_is_read(tmp_path):
    bomb = write_fmu(tmp_path / "bomb.fmu", ("modelDescription.xml", 64 * MiB))
    assert bomb.stat().st_size < 200_000
    with pytest.raises(ConfigError) as exc:
        check_fmu(bomb)
    assert str(exc.value).startswith("bomb.fmu: modelDescription.xml unpacks to 64.0 MiB (")
    assert str(exc.value).endswith(" KiB, over the limit of 200 times its compressed size for a member above 1.0 "
                                   "MiB (a zip bomb?); if you trust the archive, set COSIM_MAX_RATIO to more than "
                                   "200")
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "fmu", str(bomb)], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stderr.startswith("cosim: configuration error: bomb.fmu: modelDescription.xml unpacks to 64.0 MiB")
    assert "Traceback" not in proc.stderr and "COSIM_MAX_RATIO" in proc.stderr


def test_a_model_description_is_read_within_its_own_bound(tmp_path, monkeypatch):
    fmu = write_fmu(tmp_path / "big.fmu", xml=XML + " " * (3 * MiB))
    monkeypatch.setenv("COSIM_MAX_DESCRIPTION_BYTES", str(2 * MiB))
    monkeypatch.setenv("COSIM_MAX_RATIO", "100000")
    with pytest.raises(ConfigError) as exc:
        check_fmu(fmu)
    assert str(exc.value).startswith("big.fmu: modelDescription.xml unpacks to 3.0 MiB, over the limit of 2.0 MiB "
                                     "for a description read into memory; if you trust the archive, set "
                                     "COSIM_MAX_DESCRIPTION_BYTES to more than 2097152")
    monkeypatch.setenv("COSIM_MAX_DESCRIPTION_BYTES", str(4 * MiB))
    md, _, _ = check_fmu(fmu)
    assert md is not None and md.model_name == "PaperA"


def test_an_fmu_past_the_unpacked_limit_is_refused_and_leaves_nothing(tmp_path, monkeypatch):
    fmu = write_fmu(tmp_path / "heavy.fmu", ("resources/table.bin", 40 * MiB))
    monkeypatch.setenv("COSIM_MAX_RATIO", "100000")
    monkeypatch.setenv("COSIM_MAX_UNPACKED_BYTES", str(32 * MiB))
    expected = ("heavy.fmu: resources/table.bin unpacks to 40.0 MiB, which brings the archive to 40.0 MiB, over "
                "the limit of 32.0 MiB unpacked; if you trust the archive, set COSIM_MAX_UNPACKED_BYTES to more "
                "than 33554432")
    with pytest.raises(ConfigError) as exc:
        check_fmu(fmu)
    assert str(exc.value) == expected
    md = read_model_description(XML)
    with pytest.raises(ConfigError) as exc:
        open_instance(fmu, md, "ModelExchange")
    assert str(exc.value) == expected
    assert list((tmp_path / "tmp").iterdir()) == []


def test_headers_that_lie_are_caught_while_unpacking_and_nothing_is_left(tmp_path, monkeypatch):
    """With the check of the headers skipped (as if they said less than the members hold), the count while
    copying refuses the bomb and the folder it was going into is removed."""
    fmu = write_fmu(tmp_path / "liar.fmu", ("resources/table.bin", 16 * MiB))
    monkeypatch.setattr(archive, "check_archive", lambda *args: None)
    with pytest.raises(ConfigError) as exc:
        open_instance(fmu, read_model_description(XML), "ModelExchange")
    assert str(exc.value).startswith("liar.fmu: resources/table.bin unpacks to at least ")
    assert "over the limit of 200 times its compressed size" in str(exc.value)
    assert list((tmp_path / "tmp").iterdir()) == []
    monkeypatch.setenv("COSIM_MAX_RATIO", "100000")
    monkeypatch.setenv("COSIM_MAX_UNPACKED_BYTES", str(4 * MiB))
    with pytest.raises(ConfigError) as exc:
        open_instance(fmu, read_model_description(XML), "ModelExchange")
    assert str(exc.value) == ("liar.fmu: resources/table.bin unpacks to at least 4.0 MiB, which brings the archive "
                              "to at least 4.0 MiB, over the limit of 4.0 MiB unpacked; if you trust the archive, "
                              "set COSIM_MAX_UNPACKED_BYTES to more than 4194304")
    assert list((tmp_path / "tmp").iterdir()) == []


def test_a_damaged_member_is_refused_and_leaves_nothing(tmp_path):
    fmu = tmp_path / "damaged.fmu"
    with zipfile.ZipFile(fmu, "w") as z:  # stored: the bytes are there to be spoiled
        z.writestr("modelDescription.xml", XML)
        z.writestr("resources/data.txt", b"A" * 1000)
    raw = fmu.read_bytes()
    fmu.write_bytes(raw.replace(b"A" * 1000, b"A" * 999 + b"B", 1))
    with pytest.raises(ConfigError) as exc:
        open_instance(fmu, read_model_description(XML), "ModelExchange")
    assert str(exc.value).startswith("damaged.fmu: resources/data.txt cannot be unpacked (Bad CRC-32")
    assert list((tmp_path / "tmp").iterdir()) == []


def test_a_member_outside_the_archive_is_refused(tmp_path):
    fmu = tmp_path / "escape.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", XML)
        z.writestr("../../escaped.txt", b"x")
    with pytest.raises(ConfigError, match=r"escape.fmu holds a file outside the archive's folder: "
                                          r"'\.\./\.\./escaped\.txt'"):
        check_fmu(fmu)
    assert not (tmp_path.parent / "escaped.txt").exists()


def test_what_is_unpacked_is_private_whatever_the_umask(tmp_path, no_umask):
    fmu = write_fmu(tmp_path / "part.fmu")
    with zipfile.ZipFile(fmu, "a") as z:
        z.writestr("resources/deep/er/table.csv", "1,2\n")
    into = tmp_path / "into"
    into.mkdir(mode=0o700)
    with zipfile.ZipFile(fmu) as z:
        unpack(z, into, "part.fmu", Limits())
    found = everything(into)
    assert {p.relative_to(into).as_posix() for p in found if p.is_file()} == {
        "modelDescription.xml", "binaries/linux64/paper_a.so", "resources/deep/er/table.csv"}
    assert all(mode(p) == (0o700 if p.is_dir() else 0o600) for p in found), [(p, oct(mode(p))) for p in found]


def test_an_fmu_instance_unpacks_into_a_private_folder(tool_fmus, no_umask):
    from cosim_bus.fmi import FMU

    sub = FMU(fmu=str(tool_fmus["oscillator"]))
    directory = sub._inst.directory
    assert mode(directory) == 0o700 and os.lstat(directory).st_uid == os.getuid()
    assert not [p for p in everything(directory) if mode(p) & 0o022]
    del sub


# -- bombs in an SSP ---------------------------------------------------------------------------------------

def test_an_ssp_bomb_is_refused_and_the_cache_keeps_nothing(tmp_path):
    ssp = write_ssp(tmp_path / "track.ssp", fake_fmus(), bomb=("resources/oscillator.fmu", 64 * MiB))
    assert ssp.stat().st_size < 200_000
    with pytest.raises(ConfigError) as exc:
        expand_ssp(dict(RAW), tmp_path)
    assert str(exc.value).startswith("ssp: track.ssp: resources/oscillator.fmu unpacks to 64.0 MiB (")
    assert "over the limit of 200 times its compressed size" in str(exc.value)
    assert "set COSIM_MAX_RATIO to more than 200" in str(exc.value)
    assert not (tmp_path / "cache").exists() or everything(tmp_path / "cache" / "ssp") == []


def test_an_ssp_past_the_unpacked_limit_is_refused(tmp_path, monkeypatch):
    write_ssp(tmp_path / "track.ssp", fake_fmus(), bomb=("resources/oscillator.fmu", 40 * MiB))
    monkeypatch.setenv("COSIM_MAX_RATIO", "100000")
    monkeypatch.setenv("COSIM_MAX_UNPACKED_BYTES", str(32 * MiB))
    with pytest.raises(ConfigError) as exc:
        expand_ssp(dict(RAW), tmp_path)
    assert str(exc.value) == (
        "ssp: track.ssp: resources/oscillator.fmu unpacks to 40.0 MiB, which brings the archive to 40.0 MiB, over "
        "the limit of 32.0 MiB unpacked; if you trust the archive, set COSIM_MAX_UNPACKED_BYTES to more than "
        "33554432")


def test_an_ssp_bomb_with_headers_that_lie_leaves_no_partial_folder_in_the_cache(tmp_path, monkeypatch):
    write_ssp(tmp_path / "track.ssp", fake_fmus(), bomb=("resources/oscillator.fmu", 16 * MiB))
    monkeypatch.setattr(archive, "check_archive", lambda *args: None)
    with pytest.raises(ConfigError) as exc:
        expand_ssp(dict(RAW), tmp_path)
    assert str(exc.value).startswith("ssp: track.ssp: resources/oscillator.fmu unpacks to at least ")
    assert "COSIM_MAX_RATIO" in str(exc.value)
    assert everything(cache_root()) == []  # neither the folder nor its partial extraction


def test_an_extraction_cut_short_by_sigterm_leaves_nothing(tmp_path, monkeypatch):
    """SIGTERM in a run raises Stopped (a KeyboardInterrupt) in the main thread: neither the instance's folder
    nor the SSP cache keeps what was written before it."""
    import signal

    from cosim_bus.runtime.signals import Stopped

    copy = archive._Count.copy

    def stopped_after_one(self, info, src, out, bound=None):
        if self.total:
            raise Stopped(signal.SIGTERM)
        return copy(self, info, src, out, bound)

    monkeypatch.setattr(archive._Count, "copy", stopped_after_one)
    with pytest.raises(Stopped):
        open_instance(write_fmu(tmp_path / "part.fmu"), read_model_description(XML), "ModelExchange")
    assert list((tmp_path / "tmp").iterdir()) == []
    write_ssp(tmp_path / "track.ssp", fake_fmus())
    with pytest.raises(Stopped):
        expand_ssp(dict(RAW), tmp_path)
    assert everything(cache_root()) == []
