"""The contract wing: the Part-HOE ONNX file's contract, below every other wing.

model_file.py is what ``export/`` (which writes Part-HOE files) and the runtime (which reads them) must agree on:
tensor names, the crop size, the bin layout, the joint count, the preprocessing constants and the metadata keys
with their parsing, the fidelity verdicts among them. It imports nothing but runtime.errors. Details:
docs/onnx_contract.md.

Exports to the other wings (the engine reads the verdicts, the detectors refuse a HOE file, the HOE estimator
configures itself, export writes the metadata): every name below.
"""


# The exports load their module on first use (PEP 562), as every wing's do.
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {name: "runtime.contract.model_file" for name in (
    "BIN_WIDTH_DEG", "CONFIDENCE", "FIDELITY", "FIDELITY_FIGURES", "HEATMAPS", "HEATMAP_HW", "IMAGENET_MEAN_RGB",
    "IMAGENET_STD_RGB", "INPUT_HW", "INPUT_NAME", "LABEL_ROUNDINGS", "ModelMeta", "NUM_BINS", "NUM_JOINTS",
    "ORIENTATION", "RANDOM_INIT", "REQUIRED_OUTPUTS", "build_meta", "format_fidelity", "is_part_hoe",
    "output_names", "parse_fidelity", "parse_meta")})
