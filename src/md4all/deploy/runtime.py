"""Run exported depth models: ``load_exported(path)`` -> a callable ``[B,3,H,W] -> [B,1,H,W]``.

:class:`OnnxRunner` (``.onnx``, onnxruntime with all graph optimisations; needs the ``export``
extra), :class:`TorchScriptRunner` (``.pt`` and the other :data:`TORCHSCRIPT_SUFFIXES`) and
:class:`AotiRunner` (``.pt2``, AOTInductor, CPU only; needs only PyTorch). Each reads the
:class:`~md4all.deploy.model.ExportInfo` stored in its file as ``runner.info``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor

from md4all.deploy.model import INPUT_NAME, METADATA_KEY, OUTPUT_NAME, ExportError, ExportInfo

TORCHSCRIPT_SUFFIXES = (".pt", ".pts", ".ts", ".torchscript")
AOTI_SUFFIX = ".pt2"
EXPORTED_SUFFIXES = (".onnx", AOTI_SUFFIX, *TORCHSCRIPT_SUFFIXES)


def stored_info(text: str | None, path: Path) -> ExportInfo:
    """The :class:`ExportInfo` of the JSON ``text`` stored in the exported file ``path``.

    Raises:
        ExportError: no (or unreadable) md4all metadata.
    """
    if not text:
        raise ExportError(f"{path} has no md4all metadata: export it with md4all.deploy.export")
    return ExportInfo.from_json(text, str(path))


def default_threads() -> int:
    """Intra-op threads for exported models: the same as PyTorch uses (``torch.get_num_threads``,
    i.e. the available cores unless ``OMP_NUM_THREADS`` says otherwise)."""
    return max(1, torch.get_num_threads())


class OnnxRunner:
    """Run an exported ``.onnx`` depth model with onnxruntime.

    Args:
        path: the ``.onnx`` file (with md4all metadata).
        device: ``cpu`` or ``cuda[:N]`` (needs onnxruntime's CUDA provider).
        threads: intra-op threads; default :func:`default_threads`.
    """

    def __init__(self, path: str | Path, device: str = "cpu", threads: int | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as error:
            raise ExportError("running .onnx models needs the 'export' extra: pip install -e "
                              "'.[export]' (onnx, onnxruntime)") from error
        self.path = Path(path)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.intra_op_num_threads = threads or default_threads()
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        providers = ["CPUExecutionProvider"]
        if device.startswith("cuda"):
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise ExportError("onnxruntime has no CUDA provider here: install "
                                  "onnxruntime-gpu or use --device cpu")
            index = int(device.split(":")[1]) if ":" in device else 0
            providers = [("CUDAExecutionProvider", {"device_id": index}), "CPUExecutionProvider"]
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=providers)
        except Exception as error:  # noqa: BLE001 - onnxruntime raises its own exception types
            raise ExportError(f"onnxruntime cannot load {self.path}: {error}") from error
        meta = self.session.get_modelmeta().custom_metadata_map
        self.info = stored_info(meta.get(METADATA_KEY), self.path)

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the CPU."""
        array = images.detach().to("cpu", torch.float32).contiguous().numpy()
        return torch.from_numpy(self.session.run([OUTPUT_NAME], {INPUT_NAME: array})[0])


class TorchScriptRunner:
    """Run an exported TorchScript depth model.

    Args:
        path: the TorchScript file (with md4all metadata).
        device: a torch device string.
        optimize: apply ``torch.jit.optimize_for_inference`` (CPU only; off by default: on the
            channels_last export it measured slower).
    """

    def __init__(self, path: str | Path, device: str = "cpu", optimize: bool = False) -> None:
        self.path = Path(path)
        self.device = torch.device(device)
        extra = {METADATA_KEY: ""}
        try:
            module = torch.jit.load(str(self.path), map_location=self.device, _extra_files=extra)
        except Exception as error:  # noqa: BLE001 - TorchScript raises RuntimeError subclasses
            raise ExportError(f"cannot load {self.path} as TorchScript: {error}") from error
        self.info = stored_info(extra[METADATA_KEY], self.path)
        module.eval()
        if optimize and self.device.type == "cpu":
            module = torch.jit.optimize_for_inference(module)
        self.module = module

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the model's device."""
        with torch.inference_mode():
            return self.module(images.to(self.device, torch.float32))


class AotiRunner:
    """Run an exported AOTInductor package (``.pt2``) on the CPU.

    Args:
        path: the ``.pt2`` file (with md4all metadata).
        device: ``cpu`` (the package is compiled for the CPU).
    """

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        from torch._inductor import aoti_load_package

        self.path = Path(path)
        if torch.device(device).type != "cpu":
            raise ExportError(f"{self.path} is compiled for the CPU; use --device cpu, or the "
                              "onnx / torchscript format on a GPU")
        try:
            self.model = aoti_load_package(str(self.path))
            meta = self.model.get_metadata()
        except Exception as error:  # noqa: BLE001 - the loader raises RuntimeError and others
            raise ExportError(f"cannot load {self.path} as an AOTInductor package: "
                              f"{error}") from error
        self.info = stored_info(meta.get(METADATA_KEY), self.path)

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the CPU."""
        with torch.inference_mode():
            return self.model(images.detach().to("cpu", torch.float32).contiguous())


def load_exported(path: str | Path, device: str = "cpu", threads: int | None = None
                  ) -> OnnxRunner | TorchScriptRunner | AotiRunner:
    """An :class:`OnnxRunner` for ``.onnx``, an :class:`AotiRunner` for ``.pt2`` files, else a
    :class:`TorchScriptRunner`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"exported model not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".onnx":
        return OnnxRunner(path, device, threads)
    if suffix == AOTI_SUFFIX:
        return AotiRunner(path, device)
    return TorchScriptRunner(path, device)


def parity_error(reference: Callable[[Tensor], Tensor], exported: Callable[[Tensor], Tensor],
                 images: Tensor) -> float:
    """Largest absolute depth difference (metres) between two models on ``images [B,3,H,W]``."""
    with torch.inference_mode():
        expected = reference(images).float().cpu()
        actual = exported(images).float().cpu()
    if actual.shape != expected.shape:
        raise ExportError(f"exported model returns {list(actual.shape)}, PyTorch "
                          f"{list(expected.shape)}")
    return float((actual - expected).abs().max())

