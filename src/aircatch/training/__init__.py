"""Training code for aircatch's learned models (PyTorch).

This package is the only part of aircatch that imports ``torch``; install it with
``pip install -e .[train]``.  What it produces (ONNX files and their JSON sidecars) is run by
:mod:`aircatch.perception` with ONNX Runtime only.
"""
