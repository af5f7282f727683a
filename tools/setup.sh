#!/usr/bin/env bash
# Installs what the tests and the GPU backend need on a fresh Debian machine:
# Mesa's CPU Vulkan driver (lavapipe) and the Vulkan loader, Slurm and munge (for the
# single-node Slurm test of `reefscout evaluate`), Debian's Chromium (the label page's
# browser test drives it headless; Firefox ESR and Python's websockets for the same check
# in Firefox), and from PyPI onnxruntime, oneDNN (the AMX bf16 scoring engine loads its
# libdnnl.so.3), OpenVINO (`embed --runtime openvino` loads its libopenvino_c.so) and onnx
# (an embed test builds a small ViT with tools/make_vit_random.py), and GDAL's command-line
# tools and Python bindings (gdal-bin, python3-gdal: the import tests' oracle).
# Safe to run again: it skips what is already there.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
sudo_if_needed() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }
if ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || ! ldconfig -p | grep -q libvulkan.so.1; then
    sudo_if_needed apt-get update -qq
    sudo_if_needed apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
fi
if ! command -v sbatch >/dev/null 2>&1 || ! [ -x /usr/sbin/slurmctld ] || ! [ -x /usr/sbin/munged ]; then
    sudo_if_needed apt-get update -qq
    sudo_if_needed apt-get install -y -qq slurm-wlm munge >/dev/null
fi
if [ ! -x /usr/bin/chromium ]; then
    sudo_if_needed apt-get update -qq
    sudo_if_needed apt-get install -y -qq chromium >/dev/null
fi
if [ ! -x /usr/bin/firefox-esr ]; then
    sudo_if_needed apt-get update -qq
    sudo_if_needed apt-get install -y -qq firefox-esr >/dev/null
fi
if ! command -v gdalinfo >/dev/null 2>&1 || ! command -v gdaltransform >/dev/null 2>&1 || ! command -v gdallocationinfo >/dev/null 2>&1 || ! /usr/bin/python3 -c "from osgeo import gdal" >/dev/null 2>&1; then
    sudo_if_needed apt-get update -qq
    sudo_if_needed apt-get install -y -qq gdal-bin python3-gdal >/dev/null
fi
if ! python3 -c "import websockets" >/dev/null 2>&1; then
    python3 -m pip install -q websockets==17.4
fi
if ! python3 -c "import onnxruntime" >/dev/null 2>&1; then
    python3 -m pip install -q onnxruntime==1.31.1
fi
if ! python3 -c "import os, sys; sys.exit(not os.path.isfile(os.path.join(sys.prefix, 'lib', 'libdnnl.so.3')))" >/dev/null 2>&1; then
    python3 -m pip install -q onednn-cpu-gomp==2023.2.0
fi
if ! python3 -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('openvino') is None)" >/dev/null 2>&1; then
    python3 -m pip install -q openvino==2026.4.1
fi
if ! python3 -c "import onnx, numpy" >/dev/null 2>&1; then
    python3 -m pip install -q onnx==1.23.2
fi
if ! python3 -c "import PIL" >/dev/null 2>&1; then
    python3 -m pip install -q pillow==13.0.0
fi
