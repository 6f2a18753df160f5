"""The lock file agrees with pyproject.toml: every requirement pinned, inside its range."""

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

tomllib = pytest.importorskip("tomllib")  # Python 3.11+ (the lock's Python)

ROOT = Path(__file__).resolve().parents[3]
LOCK = ROOT / "requirements" / "lock-py311-linux-x86_64.txt"
#: The platform the lock is compiled for (scripts/lock.sh).
LOCK_ENV = {
    "python_version": "3.11",
    "python_full_version": "3.11.7",
    "platform_machine": "x86_64",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
}


def locked_versions(text: str) -> dict[str, Version]:
    pins = re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", text, flags=re.MULTILINE)
    return {canonicalize_name(name): Version(v) for name, v in pins}


def project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lines = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        lines += extra
    reqs = [Requirement(line) for line in lines]
    own = canonicalize_name(project["name"])
    return [r for r in reqs if canonicalize_name(r.name) != own]


def test_lock_pins_every_requirement_inside_its_range():
    locked = locked_versions(LOCK.read_text())
    checked = 0
    for req in project_requirements():
        if req.marker is not None and not req.marker.evaluate(LOCK_ENV):
            continue
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} is required but not in {LOCK.name}: run `make lock`"
        assert req.specifier.contains(locked[name], prereleases=True), (
            f"{LOCK.name} pins {req.name}=={locked[name]}, outside pyproject.toml's "
            f"'{req.specifier}': run `make lock`"
        )
        checked += 1
    assert checked >= 20  # the base dependencies and the extras' were all seen


def test_lock_holds_the_cpu_torch_build_and_hashes():
    text = LOCK.read_text()
    assert locked_versions(text)["torch"] == Version("2.13.0+cpu")
    blocks = re.split(r"\n(?=[A-Za-z0-9_.-]+==)", text.split("\n", 2)[2])
    unhashed = [b.split()[0] for b in blocks if "==" in b and "--hash=sha256:" not in b]
    assert not unhashed, f"pins without a hash: {unhashed}"


@pytest.mark.parametrize(
    ("lock", "req", "ok"),
    [("numpy==2.4.6 \\\n", "numpy>=1.24", True), ("numpy==1.23.0 \\\n", "numpy>=1.24", False)],
)
def test_the_range_check_itself(lock, req, ok):
    r = Requirement(req)
    assert r.specifier.contains(locked_versions(lock)["numpy"]) is ok
