"""The command line: run every shipped scene file, exit codes, export, plot, bench, demo, and a
run killed with SIGKILL and resumed, bit-identical to an uninterrupted one."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import cli, io
from jaxgran.cli import EXIT_INPUT, EXIT_OK, EXIT_UNSTABLE, main
from jaxgran.run import step

# shortened runs of the shipped files: (t_end, save_every) [s]
QUICK = {"pulse": (1.0, 0.5), "zalesak": (0.02, 0.01), "sheared_layer": (5.0, 2.5),
         "cahn_hilliard_box": (1.0, 0.5), "prescribed_drum": (0.04, 0.02), "drum": (0.002, 0.001),
         "column_collapse": (0.002, 0.001), "silo": (0.002, 0.001), "two_blade_mixer": (0.002, 0.001),
         "shear_cell": (0.002, 0.001), "axial_drum": (1.0, 0.5), "bladed_mixer": (0.001, 0.0005)}


def _cli(capsys, *argv):
    """``jaxgran ARGV --json`` in this process: (exit code, parsed JSON line)."""
    code = main([*argv, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1])


def _script():
    exe = Path(sys.executable).with_name("jaxgran")
    exe = exe if exe.exists() else shutil.which("jaxgran")
    if exe is None:
        pytest.skip("the jaxgran console script is not installed")
    return os.fspath(exe)


def _subprocess_env():
    env = dict(os.environ)
    env.pop("JAX_ENABLE_X64", None)  # the CLI runs in the scene's precision, float32 here
    return env


@pytest.mark.parametrize("name", sorted(QUICK))
def test_run_every_shipped_scene(name, tmp_path, capsys):
    t_end, save_every = QUICK[name]
    out = tmp_path / f"{name}.h5"
    sets = [f"run.t_end={t_end}", f"run.save_every={save_every}"]
    code, result = _cli(capsys, "run", name, *sum((["--set", s] for s in sets), []),
                        "--out", str(out), "--quiet")
    assert code == EXIT_OK and result["saves"] == 3 and result["hdf5"] == str(out)
    # the file holds what the same scene gives through the Python API
    scene, params, run = jg.load_scene_file(name, sets)
    traj = jg.simulate(scene, params, run.t_end, run.save_every, chunk_saves=run.chunk_saves,
                       progress=False)
    saved = io.load(out)
    np.testing.assert_array_equal(saved["conc"], np.asarray(traj.conc))
    np.testing.assert_array_equal(saved["evf"], np.asarray(traj.evf))
    assert saved["conc"].dtype == np.float32 and saved["scene"]["name"] == scene.name


def test_bad_input_exits_2_with_the_nearest_key(capsys):
    code, result = _cli(capsys, "run", "zalesak", "--set", "params.rmp=30")
    assert code == EXIT_INPUT and result["exit_code"] == EXIT_INPUT
    assert "did you mean 'params.rpm'?" in result["error"]
    assert main(["export", "missing.h5"]) == EXIT_INPUT
    assert "no such file" in capsys.readouterr().err


def test_console_script_in_a_subprocess(tmp_path):
    cmd = [_script(), "run", "prescribed_drum", "--set", "scene.dxx=1e-3", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=_subprocess_env(),
                          timeout=120)
    assert proc.returncode == EXIT_INPUT
    assert json.loads(proc.stdout)["error"].endswith("did you mean 'scene.dx'?")
    assert "jaxgran: unknown key 'scene.dxx'" in proc.stderr


def test_unstable_run_exits_3(tmp_path, capsys, monkeypatch):
    """A diffusion operator that turns NaN after t = 0.75 s: exit 3, the good saves kept."""
    good = step._OPERATORS["diffusion"]

    def poisoned(scene, state, material, params, kin, dt):
        conc, ratio = good(scene, state, material, params, kin, dt)
        return jnp.where(state.t > 0.75, jnp.nan, conc), ratio

    monkeypatch.setitem(step._OPERATORS, "diffusion", poisoned)
    # a scene no other test runs: the poisoned step stays in the jit cache under its scene
    code, result = _cli(capsys, "run", "pulse", "--set", "scene.dim=1", "--set", "scene.half_width=0.9",
                        "--set", "run.t_end=2.0", "--set", "run.save_every=0.5",
                        "--out", str(tmp_path / "bad.h5"), "--quiet")
    assert code == EXIT_UNSTABLE and "field 'conc'" in result["error"]
    assert io.load(tmp_path / "bad.h5")["t"].tolist() == [0.0, 0.5, 1.0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 2D drum and a 1D pulse run file made by ``jaxgran run``."""
    folder = tmp_path_factory.mktemp("runs")
    drum, pulse = folder / "drum.h5", folder / "pulse.h5"
    # the runs of test_run_every_shipped_scene: compiled once per process
    t_end, save_every = QUICK["prescribed_drum"]
    assert main(["run", "prescribed_drum", "--set", f"run.t_end={t_end}", "--set",
                 f"run.save_every={save_every}", "--out", str(drum), "--quiet"]) == EXIT_OK
    assert main(["run", "pulse", "--set", "scene.dim=1", "--set", "run.t_end=2.0", "--set",
                 "run.save_every=0.5", "--out", str(pulse), "--quiet"]) == EXIT_OK
    return drum, pulse


def _png(path):
    data = Path(path).read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_plot_makes_pngs(runs, tmp_path, capsys):
    drum, pulse = runs
    code, result = _cli(capsys, "plot", str(drum), "--out", str(tmp_path / "figs"))
    assert code == EXIT_OK and set(result["figures"]) == {"snapshots", "indices"}
    assert all(_png(p) for p in result["figures"].values())
    assert Path(result["figures"]["snapshots"]).parent == tmp_path / "figs"
    code, result = _cli(capsys, "plot", str(pulse))  # 1D: profiles, next to the run file
    assert code == EXIT_OK and all(_png(p) for p in result["figures"].values())
    assert Path(result["figures"]["snapshots"]).parent == pulse.with_name("pulse_figures")


def test_export_commands(runs, tmp_path, capsys):
    drum, _ = runs
    code, result = _cli(capsys, "export", str(drum), "--format", "xdmf", "--out",
                        str(tmp_path / "drum.xdmf"))
    assert code == EXIT_OK and Path(result["out"]).exists() and (tmp_path / "drum.h5").exists()
    assert result["cell_data"] == ["evf", "conc_0", "solid", "velocity", "gamma_dot"]
    code, result = _cli(capsys, "export", str(drum), "--format", "vtu", "--out", str(tmp_path / "v"))
    assert code == EXIT_OK and result["out"] == str(tmp_path / "v" / "drum.pvd")
    assert len(list((tmp_path / "v").glob("drum_*.vtu"))) == result["saves"]


def test_resume_refuses_another_save_interval(runs, tmp_path, capsys):
    """The driver resumes by counting saves: another save_every would silently stop early."""
    path = tmp_path / "pulse.h5"
    shutil.copy(runs[1], path)
    code, result = _cli(capsys, "run", "pulse", "--set", "scene.dim=1", "--set", "run.t_end=4.0",
                        "--set", "run.save_every=1.0", "--out", str(path), "--resume", "--quiet")
    assert code == EXIT_INPUT and "the save interval of" in result["error"]
    assert "run.save_every" in result["error"]


def test_info_and_builtin_bench(capsys):
    code, result = _cli(capsys, "info")
    assert code == EXIT_OK and set(result["scene_files"]) == set(QUICK)
    code, result = _cli(capsys, "bench", "--builtin", "--quick", "--quiet")
    assert code == EXIT_OK and result["finite"] and result["ms_per_step"] > 0


def test_demo_quick_figures(tmp_path, capsys):
    code, result = _cli(capsys, "demo", "--quick", "--out", str(tmp_path), "--quiet")
    assert code == EXIT_OK and set(result["figures"]) == {"snapshots", "mixing_index"}
    assert all(_png(p) for p in result["figures"].values())
    assert 0.3 < result["M_at_revolutions"]["1"] < 1.0


def _saves(path) -> int:
    """Complete saves in a run file another process is writing (0 while unreadable)."""
    try:
        return len(io.saved_times(path))
    except jg.JaxgranError:
        return 0


@pytest.mark.heavy
def test_killed_run_resumes_bit_identical(tmp_path):
    """SIGKILL a ``jaxgran run`` once its file holds a few saves, resume it with ``--resume``:
    the final file equals an uninterrupted run's (t, step, evf, conc) bit for bit.

    The three processes share a persistent compilation cache (the uninterrupted run fills it),
    so the later two start in seconds; the cache does not change what the steps compute."""
    exe, env = _script(), _subprocess_env()
    env["JAX_COMPILATION_CACHE_DIR"] = os.fspath(tmp_path / "jax-cache")
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    sets = ["scene.dx=1e-3", "run.t_end=12", "run.save_every=0.4", "run.chunk_saves=1"]
    args = ["run", "prescribed_drum", *sum((["--set", s] for s in sets), []), "--quiet"]
    total = 31

    whole = tmp_path / "whole.h5"
    ref = subprocess.run([exe, *args, "--out", str(whole), "--json"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert ref.returncode == EXIT_OK, ref.stderr
    assert json.loads(ref.stdout)["saves"] == total

    killed = tmp_path / "killed.h5"
    proc = subprocess.Popen([exe, *args, "--out", str(killed)], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while _saves(killed) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    at_kill = _saves(killed)
    assert 3 <= at_kill < total, f"killed with {at_kill} of {total} saves written"

    resumed = subprocess.run([exe, *args, "--out", str(killed), "--resume", "--json"], cwd=tmp_path,
                             env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == EXIT_OK, resumed.stderr
    assert json.loads(resumed.stdout)["resumed"] is True

    a, b = io.load(whole), io.load(killed)
    assert len(a["t"]) == total and a["evf"].dtype == np.float32
    for key in ("t", "step", "evf", "conc"):
        np.testing.assert_array_equal(b[key], a[key])


@pytest.mark.heavy
def test_calibrate_and_sweep_commands(tmp_path, capsys):
    """`jaxgran calibrate` moves chi towards a curve made with chi = 0.3 from chi = 0.1, and
    `jaxgran sweep` runs a 2 x 2 grid whose entries equal single runs."""
    import numpy as np

    import jaxgran as jg
    from jaxgran.setup.scenefile import load_scene_file, resolve

    sets = ["--set", "scene.dx=3.5e-3", "--set", "run.t_end=1.0", "--set", "run.save_every=0.25"]
    scene, params, run = load_scene_file(resolve("prescribed_drum"),
                                         ["scene.dx=3.5e-3", "run.t_end=1.0", "run.save_every=0.25"])
    traj = jg.simulate(scene, params.replace(chi=0.3), 1.0, 0.25, progress=False)
    M = np.asarray(jg.metrics.mixing_index(traj))
    csv = tmp_path / "target.csv"
    csv.write_text("t,M\n" + "".join(f"{t},{m}\n" for t, m in zip(np.asarray(traj.t), M)))
    code, fit = _cli(capsys, "calibrate", "prescribed_drum", "--target", str(csv), "--steps", "5",
                     "--set", "params.chi=0.1", *sets)
    assert code == 0 and fit["loss_final"] < fit["loss_initial"] and fit["fitted"]["chi"] > 0.1
    code, res = _cli(capsys, "sweep", "prescribed_drum", "--grid", "chi=0.1,0.3", "--grid",
                     "fill=0.35,0.4", *sets)
    assert code == 0 and res["runs"] == 4
    single = jg.simulate(scene, params.replace(chi=0.3, fill=0.35), 1.0, 0.25, progress=False)
    np.testing.assert_allclose(res["M_final"][1][0], float(jg.metrics.mixing_index(single)[-1]),
                               rtol=1e-5)
    code, _ = _cli(capsys, "sweep", "prescribed_drum", "--grid", "chi")
    assert code == 2


def test_ctrl_c_exits_130_with_the_resume_command(tmp_path):
    """SIGINT (Ctrl-C) during ``jaxgran run``: no traceback, exit 130, a closed file with the
    complete saves, and the command that continues it. The signal goes once the progress on
    stderr (whole lines: not a terminal) has reported three saves, so it lands mid-run however
    fast or loaded the machine is."""
    import threading

    exe, env = _script(), _subprocess_env()
    sets = ["scene.dx=1e-3", "run.t_end=40", "run.save_every=0.4", "run.chunk_saves=1"]
    out = tmp_path / "stopped.h5"
    cmd = [exe, "run", "prescribed_drum", *sum((["--set", s] for s in sets), []), "--out", str(out)]
    # the child gets the default SIGINT disposition: a suite launched in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python then installs no handler
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []

    def pump():
        for line in proc.stderr:
            lines.append(line)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    deadline = time.monotonic() + 240
    # the first chunk's line, then one "saves/s" line per later save
    def reported() -> int:
        return sum("saves/s" in x for x in list(lines))

    while reported() < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before three saves were reported"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    err = "".join(lines)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert f"--out {out} --resume" in err and "--set run.t_end=40" in err
    assert len(io.load(out)["t"]) >= 3


def test_resume_of_a_missing_file_is_refused_and_version_prints(tmp_path, capsys):
    code, result = _cli(capsys, "run", "pulse", "--out", str(tmp_path / "none.h5"), "--resume", "--quiet")
    assert code == EXIT_INPUT and "--resume" in result["error"] and "existing run file" in result["error"]
    assert not (tmp_path / "none.h5").exists()
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("jaxgran ")
    (tmp_path / "file").write_text("x")
    code, result = _cli(capsys, "demo", "--out", str(tmp_path / "file"), "--quick", "--quiet")
    assert code == EXIT_INPUT and "--out" in result["error"]


def test_mixing_rate_fit_is_reported_only_when_well_posed():
    from jaxgran.cli import _mixing_rate_fit

    t = np.linspace(0.0, 12.0, 121)
    good = _mixing_rate_fit(jg.metrics.fit_mixing_rate, t, 0.9 - 0.9 * np.exp(-0.5 * t))
    assert abs(good["M0"] - 0.9) < 1e-3 and abs(good["k_per_s"] - 0.5) < 1e-3 and good["rms"] < 1e-6
    short = _mixing_rate_fit(jg.metrics.fit_mixing_rate, t[:30], 0.9 - 0.9 * np.exp(-0.02 * t[:30]))
    assert short["reported"] is False and "run longer" in short["why"]


def _significant_digits(number: str) -> int:
    return len(number.lstrip("-").split("e")[0].replace(".", "").lstrip("0"))


def test_summary_of_a_segregating_run(tmp_path, capsys):
    """A segregating scene reports its segregation index (its M ends at 0 by definition); the
    printed figures have at most 3 significant digits; the header counts the saves the summary
    counts."""
    t_end, save_every = QUICK["sheared_layer"]
    out = tmp_path / "layer.h5"
    code = main(["run", "sheared_layer", "--set", f"run.t_end={t_end}", "--set",
                 f"run.save_every={save_every}", "--out", str(out)])
    printed = capsys.readouterr()
    summary = dict(line.strip().split(": ", 1) for line in printed.out.splitlines())
    assert code == EXIT_OK and "M_final" not in summary
    index = np.asarray(jg.metrics.segregation_index(io.load(out, as_trajectory=True)))
    assert index[-1] > index[0] and summary["I_final"] == f"{index[-1]:.3g}"
    assert summary["saves"] == "3" and ", 3 saves (t = 0 and every 2.5 s)" in printed.err
    for key, value in summary.items():
        if key not in ("scene_file", "hdf5"):
            for number in re.findall(r"-?\d+\.\d+(?:e[+-]\d+)?|-?\d+e[+-]\d+", value):
                assert _significant_digits(number) <= 3, (key, value)


def test_refused_step_names_the_key_and_the_value_given(capsys):
    """Diffusion at a shear rate of 1e4 1/s needs thousands of sub-steps of the pulse's step."""
    sets = ["--set", "scene.dim=1", "--set", "run.t_end=1.0", "--set", "run.save_every=0.5", "--set",
            "params.shear_rate=1e4", "--quiet"]
    code, result = _cli(capsys, "run", "pulse", *sets, "--set", "scene.dt=0.3")
    assert code == EXIT_INPUT and result["error"].startswith("scene.dt = 0.3 is not allowed: need "
                                                             "scene.dt <= ")
    assert "[scene.dt given by --set]" in result["error"] and "the step is 0.25 s" in result["error"]
    code, result = _cli(capsys, "run", "pulse", *sets)
    dt = jg.load_scene_file("pulse")[0].dt
    assert code == EXIT_INPUT and result["error"].startswith(f"scene.dt = {dt!r} is not allowed")
    assert f"[scene.dt given in {jg.scenefile.shipped()['pulse']}]" in result["error"]


def test_help_lists_every_command_and_info_prints_the_scene_files(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    text = capsys.readouterr().out
    assert e.value.code == 0 and "`" not in text and "{" not in text
    listed = [line.split()[0] for line in text.splitlines() if re.match(r" {4}\S", line)]
    assert listed == list(cli.COMMANDS)
    assert main(["info"]) == EXIT_OK
    text = capsys.readouterr().out
    for name, path in jg.scenefile.shipped().items():
        assert f"{name}: {path}" in text, name
