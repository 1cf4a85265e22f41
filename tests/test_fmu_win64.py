"""The FMU's Windows binary (binaries/win64, cross-built by scripts/build-fmu-win64.sh): what it
exports and imports, read from the PE file; and (slow) a co-simulation under Wine against the Linux
binary driven by FMPy on the same input."""

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy import read_model_description, simulate_fmu  # noqa: E402

from moldosc.cli import main  # noqa: E402

HERE = Path(__file__).parent / "win64"
OBJDUMP = "x86_64-w64-mingw32-objdump"
GCC = "x86_64-w64-mingw32-gcc"
#: Windows' own DLLs (the C runtime, the kernel, sockets, the random source): present on every Windows 10 and later.
SYSTEM_DLLS = {"kernel32.dll", "msvcrt.dll", "ntdll.dll", "userenv.dll", "ws2_32.dll", "advapi32.dll",
               "bcrypt.dll", "bcryptprimitives.dll", "api-ms-win-core-synch-l1-2-0.dll"}
DT = 5e-4


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("win64") / "testbed-p.fmu"
    assert main(["fmu", "export", "nucor-testbed", "--controller", "p", "--out", str(path)]) == 0
    return path


def _members(fmu: Path, folder: Path) -> tuple[Path, Path]:
    identifier = read_model_description(str(fmu)).coSimulation.modelIdentifier
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder / "binaries" / "win64" / f"{identifier}.dll", folder / "binaries" / "linux64" / f"{identifier}.so"


def test_the_windows_binary_exports_what_the_linux_one_does_and_needs_only_windows(fmu, tmp_path):
    if shutil.which(OBJDUMP) is None:
        pytest.fail(f"{OBJDUMP} is missing: scripts/setup.sh installs it with the Windows build")
    dll, so = _members(fmu, tmp_path)
    pe = subprocess.run([OBJDUMP, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
    assert "file format pei-x86-64" in subprocess.run([OBJDUMP, "-f", str(dll)], capture_output=True, text=True,
                                                     check=True).stdout
    exports = set(re.findall(r"^\s*\[\s*\d+\]\s+(fmi2\w+)", pe, re.MULTILINE))
    elf = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    linux = set(re.findall(r"\sT (fmi2\w+)$", elf, re.MULTILINE))
    assert len(linux) >= 30 and exports == linux, sorted(exports ^ linux)
    imports = {name.lower() for name in re.findall(r"DLL Name: (\S+)", pe)}
    # No MinGW runtime DLL (libgcc_s, libwinpthread) that a Windows machine would not have.
    assert imports and imports <= SYSTEM_DLLS, sorted(imports - SYSTEM_DLLS)


def _wine() -> str:
    wine = shutil.which("wine64") or ("/usr/lib/wine/wine64" if Path("/usr/lib/wine/wine64").exists() else None)
    if wine is None:
        installed = subprocess.run(["apt-get", "install", "-y", "--no-install-recommends", "-qq", "wine64"],
                                   capture_output=True, text=True)
        if installed.returncode != 0 or not Path("/usr/lib/wine/wine64").exists():
            pytest.skip(f"Wine (Debian's wine64) could not be installed here: {installed.stderr.strip()[-200:]}")
        wine = "/usr/lib/wine/wine64"
    return wine


@pytest.mark.slow
def test_the_windows_binary_under_wine_follows_the_linux_one(fmu, tmp_path):
    """1 s of the P loop on a 3 mm / 4.6 Hz reference through the DLL under Wine and through the .so under
    FMPy. Measured: max |Δx_m| 3.1e-12 m (x_m up to 8.2 mm), the two C libraries' sin/exp (Wine's msvcrt
    against glibc) differing in their last bits; bit-identical results across systems are not to be had."""
    wine = _wine()
    dll, _ = _members(fmu, tmp_path)
    md = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    subprocess.run([GCC, "-O2", "-o", str(tmp_path / "cosim.exe"), str(HERE / "cosim.c")], check=True)
    # Beside the program: Windows looks for a DLL's imports in the program's folder.
    subprocess.run([GCC, "-O2", "-shared", "-o", str(tmp_path / "bcryptprimitives.dll"),
                    str(HERE / "bcryptprimitives.c"), "-lbcrypt"], check=True)
    steps = 2000
    env = {"WINEPREFIX": str(tmp_path / "wine"), "WINEDEBUG": "-all", "HOME": str(tmp_path),
           "PATH": "/usr/bin:/bin"}
    uri = "file:///Z:" + str(tmp_path / "resources").replace("\\", "/")
    program = [str(tmp_path / "cosim.exe"), "Z:" + str(dll).replace("/", "\\"), md.guid, uri]
    run = subprocess.run([wine, *program, str(refs["r"]), str(refs["x_m"]), str(steps), str(DT), "3e-3", "4.6"],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    windows = np.array([float(v) for v in run.stdout.split()])
    t = np.arange(steps + 1) * DT
    linux = simulate_fmu(str(fmu), stop_time=steps * DT, step_size=DT, output_interval=DT, output=["x_m"],
                         input=np.array(list(zip(t, 3e-3 * np.sin(2 * np.pi * 4.6 * t))),
                                        dtype=[("time", float), ("r", float)]))["x_m"][1:steps + 1]
    assert windows.shape == linux.shape
    assert np.max(np.abs(windows)) > 1e-3  # the mold moved
    print(f"\nwin64 under Wine vs linux64: max |Δx_m| {np.max(np.abs(windows - linux)):.3g} m "
          f"of max |x_m| {np.max(np.abs(linux)):.3g} m")
    np.testing.assert_allclose(windows, linux, rtol=0, atol=1e-9 * 0.03)
