"""deploy.sh --signing-key: the MAVLink 2 signing secret installed mode 0600 for the service
user, checked, and never printed (issue 11)."""
import os
import stat

from deploy_helpers import deploy

KEY_HEX = "c0ffee00" * 8


def _key(tmp_path, text=KEY_HEX, mode=0o644):
    path = tmp_path / "my.key"
    path.write_text(text + "\n")
    os.chmod(path, mode)  # the operator's copy may be loose; the installed one never is
    return path


def test_root_install_puts_the_key_mode_0600_and_never_prints_it(models, tmp_path):
    root = tmp_path / "root"
    res = deploy("--root", root, "--models", models, "--signing-key", _key(tmp_path))
    installed = root / "etc/deepflight/signing.key"
    assert installed.read_text().strip() == KEY_HEX
    assert stat.S_IMODE(installed.stat().st_mode) == 0o600
    assert "(would run) chown deepflight:deepflight %s" % installed in res.stdout
    assert "set signing_key = /etc/deepflight/signing.key" in res.stdout  # the shipped config has it commented
    assert KEY_HEX not in res.stdout + res.stderr


def test_remote_dry_run_stages_the_key_and_removes_it_after(models, tmp_path):
    res = deploy("jetson.local", "--models", models, "--dry-run", "--signing-key", _key(tmp_path))
    out = res.stdout
    assert "install -m 0600 %s /tmp/deepflight-stage.XXXXXX/signing.key" % (tmp_path / "my.key") in out
    assert "--signing-key /tmp/deepflight-deploy/signing.key" in out
    assert "rm -f /tmp/deepflight-deploy/signing.key" in out
    assert KEY_HEX not in out + res.stderr


def test_a_malformed_or_missing_key_is_refused_without_printing_it(models, tmp_path):
    bad = KEY_HEX[:-4] + "wxyz"
    root = tmp_path / "root"
    res = deploy("--root", root, "--models", models, "--signing-key", _key(tmp_path, bad), check=False)
    assert res.returncode == 1 and "must hold the 32-byte secret as 64 hexadecimal characters" in res.stderr
    assert bad not in res.stdout + res.stderr and not (root / "etc/deepflight/signing.key").exists()
    res = deploy("--root", root, "--models", models, "--signing-key", tmp_path / "nope", check=False)
    assert res.returncode == 1 and "not a readable file" in res.stderr
