"""Deployment of a trained depth net: :mod:`~md4all.deploy.model` (the deployed network, its
normalisation fixed and decoder folded), :mod:`~md4all.deploy.runtime` (running exported files)
and :mod:`~md4all.deploy.export` (serialising to ONNX, TorchScript, AOTInductor; the CLI)."""
