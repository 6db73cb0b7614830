"""`armor run --replay` is deterministic bit for bit; the systemd unit and drop-in pass
`systemd-analyze verify`; `make install-service` stages everything."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from armor_runtime.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOAL = "-1.0,0,0,0,0,0,0,-1.0,0,0,0,0,0,0"




def test_replay_gives_the_same_commands_bit_for_bit(recording, model_path, tmp_path, capsys):
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 8\nlatent_scale = 0.5\n'
                   '[safety]\nmax_stale_sensors = 2\n')
    outs = []
    for run in range(2):
        out = tmp_path / f"cmds{run}.jsonl"
        assert main(["run", "--config", str(cfg), "--replay", str(recording), f"--goal={GOAL}",
                     "--commands-out", str(out)]) == 0
        outs.append((out.read_bytes(), capsys.readouterr().out))
    assert outs[0] == outs[1]
    lines = outs[0][0].decode().splitlines()
    cmds = [json.loads(x) for x in lines]
    moving = [c for c in cmds if not c["hold"]]
    assert len(cmds) >= 20 and len(moving) >= 10, outs[0][1]
    assert any("sensors stale" in c["reason"] for c in cmds)  # board 9 unplugged: holds at the end
    assert len({c["candidate"] for c in moving}) >= 1 and "commands sha256:" in outs[0][1]
    # the servo followed the commands: later plans start farther along toward the goal
    assert moving[-1]["positions"][0][0] < moving[0]["positions"][0][0]


def _render(tmp_path, jetson: bool, config: str | None = None):
    dest = tmp_path / ("jetson" if jetson else "plain")
    if config is not None:  # an installed configuration is kept, and the IP policy derived from it
        (dest / "etc/armor").mkdir(parents=True)
        (dest / "etc/armor/armor.toml").write_text(config)
    args = ["make", "-s", "install-service", f"DESTDIR={dest}", f"ARMOR_BIN={shutil.which('true')}",
            f"ARMOR_PY={sys.executable}"]
    if jetson:
        args.append("JETSON=1")
    subprocess.run(args, cwd=ROOT, check=True, capture_output=True)
    return dest


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed (.ci/apt-packages)")
@pytest.mark.parametrize("jetson", [False, True])
def test_unit_passes_systemd_analyze_verify(tmp_path, jetson):
    dest = _render(tmp_path, jetson)
    unit_dir = dest / "etc/systemd/system"
    unit = unit_dir / "armor.service"
    text = unit.read_text()
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "User=armor", "DevicePolicy=closed",
                "DeviceAllow=char-ttyACM rw", "ProtectSystem=strict", "ProtectHome=yes"):
        assert key in text
    assert "@ARMOR@" not in text
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{unit_dir}:", "SYSTEMD_LOG_LEVEL": "notice"}
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], env=env, capture_output=True, text=True)
    problems = [ln for ln in (res.stdout + res.stderr).splitlines() if "armor" in ln]
    assert res.returncode == 0 and not problems, res.stdout + res.stderr
    assert (unit_dir / "armor.service.d/jetson-gpu.conf").exists() == jetson
    # Issue #16: the network is closed but for loopback, the default controller interface.
    assert "IPAddressDeny=any" in text and "IPAddressAllow=localhost" in text
    assert "IPAddressAllow=" not in (unit_dir / "armor.service.d/ip-address.conf").read_text()
    for f in ("etc/udev/rules.d/70-armor.rules", "usr/lib/sysusers.d/armor.conf", "etc/armor/armor.toml"):
        assert (dest / f).is_file()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_the_ip_policy_follows_the_configured_controller(tmp_path):
    conf = ('[interface]\nlisten = "10.1.2.5:47610"\ncontroller = "10.1.2.3:47611"\n'
            'allow_from = ["10.1.2.3", "10.1.2.4", "127.0.0.1"]\nallow_unauthenticated = true\n')
    dest = _render(tmp_path, False, conf)
    unit_dir = dest / "etc/systemd/system"
    drop = (unit_dir / "armor.service.d/ip-address.conf").read_text()
    assert "[Service]\nIPAddressAllow=10.1.2.3 10.1.2.4\n" in drop
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{unit_dir}:", "SYSTEMD_LOG_LEVEL": "notice"}
    res = subprocess.run(["systemd-analyze", "verify", str(unit_dir / "armor.service")], env=env,
                         capture_output=True, text=True)
    problems = [ln for ln in (res.stdout + res.stderr).splitlines() if "armor" in ln]
    assert res.returncode == 0 and not problems, res.stdout + res.stderr
    # The configuration the unit would refuse to start with also fails the install, in one sentence.
    bad = tmp_path / "bad"
    (bad / "etc/armor").mkdir(parents=True)
    (bad / "etc/armor/armor.toml").write_text('[interface]\nlisten = "0.0.0.0:47610"\n')
    res = subprocess.run(["make", "-s", "install-service", f"DESTDIR={bad}", f"ARMOR_BIN={shutil.which('true')}",
                          f"ARMOR_PY={sys.executable}"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode != 0 and "beyond loopback and no auth_key_file" in res.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_verify_catches_a_broken_unit(tmp_path):
    """The check above would notice a mistake: a misspelt key is reported."""
    dest = _render(tmp_path, False)
    unit = dest / "etc/systemd/system/armor.service"
    unit.write_text(unit.read_text().replace("WatchdogSec=", "WatchdogSecs="))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert "WatchdogSecs" in res.stdout + res.stderr


def test_udev_rules_match_the_boards_and_grant_the_service_group():
    text = Path(ROOT, "deploy", "70-armor.rules").read_text()
    rules = [ln for ln in text.replace("\\\n", " ").splitlines() if ln.strip() and not ln.startswith("#")]
    match = next(r for r in rules if 'ATTRS{idVendor}=="303a"' in r)
    assert 'ATTRS{idProduct}=="4001"' in match and 'GROUP="armor"' in match and 'MODE="0660"' in match
    assert 'SYMLINK+="armor/board-$attr{serial}"' in match
    sysusers = Path(ROOT, "deploy", "armor.sysusers").read_text()
    assert "u armor" in sysusers and "g armor" in sysusers


def _staged_runtime(dest, python: bool):
    """What `make install-runtime DESTDIR=dest` leaves: the venv's armor (and its python) under dest."""
    bin_dir = dest / "opt/armor/venv/bin"
    bin_dir.mkdir(parents=True)
    (bin_dir / "armor").write_text("#!/bin/sh\n")
    (bin_dir / "armor").chmod(0o755)
    if python:  # the staged venv's python, standing in for one with armor-runtime installed
        (bin_dir / "python").write_text(f'#!/bin/sh\nexec {sys.executable} "$@"\n')
        (bin_dir / "python").chmod(0o755)


def test_install_service_stages_with_destdir_alone(tmp_path):
    """Packagers give DESTDIR and nothing else: the network policy is rendered by the staged python
    (the step ran /opt/armor/venv/bin/python, which is not there, and left half a stage)."""
    dest = tmp_path / "stage"
    _staged_runtime(dest, python=True)
    res = subprocess.run(["make", "-s", "install-service", f"DESTDIR={dest}"], cwd=ROOT, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    assert "Controller on loopback" in (dest / "etc/systemd/system/armor.service.d/ip-address.conf").read_text()
    assert "ExecStart=/opt/armor/venv/bin/armor" in (dest / "etc/systemd/system/armor.service").read_text()


def test_install_service_without_a_python_stops_before_writing(tmp_path):
    dest = tmp_path / "stage"
    _staged_runtime(dest, python=False)
    res = subprocess.run(["make", "-s", "install-service", f"DESTDIR={dest}"], cwd=ROOT, capture_output=True,
                         text=True)
    first = res.stderr.splitlines()[0]
    assert res.returncode == 2 and "/opt/armor/venv/bin/python" in first and "install-runtime" in first, res.stderr
    assert sorted(p.name for p in dest.iterdir()) == ["opt"]  # nothing half-written
