import json
import platform

import numpy as np
import torch

from introspect.machine import cpu_model, machine_info

KEYS = {"cpu", "cpu_capability", "aten_cpu_capability", "machine", "system", "cores", "usable_cores", "python",
        "torch", "mujoco", "numpy"}


def test_machine_info_has_every_key_and_is_json(monkeypatch):
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    info = machine_info()
    assert KEYS <= set(info)
    assert json.loads(json.dumps(info)) == info
    assert info["torch"] == torch.__version__ and info["numpy"] == np.__version__
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["aten_cpu_capability"] is None
    assert info["python"] == platform.python_version() and info["cpu"]
    assert info["mujoco"]


def test_forced_capability_is_recorded(monkeypatch):
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")
    assert machine_info()["aten_cpu_capability"] == "default"


def test_cpu_model_on_x86_and_arm64_linux(tmp_path):
    x86 = tmp_path / "x86"
    x86.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Processor\n\n"
                   "processor\t: 1\nmodel name\t: Intel(R) Xeon(R) Processor\n")
    assert cpu_model(str(x86)) == "Intel(R) Xeon(R) Processor"
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nBogoMIPS\t: 50.00\nCPU implementer\t: 0x41\nCPU part\t: 0xd0c\n")
    assert cpu_model(str(arm)).endswith("(implementer 0x41, part 0xd0c)")
    assert cpu_model(str(tmp_path / "absent"))  # no /proc/cpuinfo: platform's answer, never empty
