"""`vidm.adapter_info()` says what `vidm info` prints."""

import subprocess

import vidm


def test_adapter_info_is_vidm_info(vidm_bin):
    printed = subprocess.run([vidm_bin, "info"], check=True, capture_output=True, text=True).stdout
    lines = dict(line.strip().split(": ", 1) for line in printed.splitlines() if ": " in line)
    info = vidm.adapter_info()
    assert info["adapter"] == lines["adapter"]
    assert info["backend"] == lines["backend"]
    assert info["device_type"] == lines["device type"]
    assert f"{info['driver']} {info['driver_info']}" == lines["driver"]
    assert f"{info['vendor']:#x}/{info['device']:#x}" == lines["vendor/device"]
    assert ("yes" if info["shader_f16"] else "no") == lines["f16 storage (SHADER_F16)"]
    assert ("yes" if info["timestamp_query"] else "no") == lines["timestamp queries"]
    for name, value in info["limits"].items():
        assert str(value) == lines[name], name
    assert len(info["limits"]) == 7
    assert info["schedule_cache"] == lines["schedule cache"]


def test_version_and_example():
    assert vidm.__version__ == "0.1.0"
    example = vidm.bundled_example()
    assert set(example) == {"weights", "config", "frames", "masks"}
