"""Image-text embedding models (CLIP-style) loaded from a local checkpoint: CLIP Score rewards, PrefVLM's scorer.

No weights can be downloaded by corerl: a checkpoint is a local folder in the Hugging Face ``transformers`` layout
(``config.json``, weights, tokenizer and image-processor files), e.g. one saved with ``save_pretrained``. LIV
(PrefVLM's model) is CLIP-architecture; a LIV checkpoint converted to that layout loads the same way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from corerl.errors import ConfigError


class ClipEmbedder:
    """Cosine similarity between frames and a text, from a CLIP model in a local folder.

    Args:
        checkpoint: The model folder.
        flag: The CLI flag that sets ``checkpoint`` (named in errors).
        device: torch device.
    """

    def __init__(self, checkpoint: str | Path, flag: str, device: str = "cpu") -> None:
        if not checkpoint:
            raise ConfigError(
                f"this method needs a local CLIP-style checkpoint (no weights can be downloaded): set {flag} PATH"
            )
        path = Path(checkpoint)
        if not (path / "config.json").exists():
            raise ConfigError(f"{flag} {path}: not a model folder (no config.json)")
        try:
            from transformers import CLIPModel, CLIPProcessor
            from transformers.utils import logging as hf_logging

            hf_logging.disable_progress_bar()
        except ImportError as err:
            raise ConfigError(f"{flag} needs the 'transformers' package: pip install 'corerl[clip]' ({err})") from err
        self.device = torch.device(device)
        self.model = CLIPModel.from_pretrained(path, local_files_only=True).to(self.device).eval()
        self.processor = CLIPProcessor.from_pretrained(path, local_files_only=True)
        self.name = f"clip:{path.name}"

    @torch.no_grad()
    def text_embedding(self, text: str) -> torch.Tensor:
        """Unit-norm embedding ``[D]`` of ``text``."""
        tokens = self.processor(text=[text], return_tensors="pt", padding=True, truncation=True).to(self.device)
        emb = _features(self.model.get_text_features(**tokens))[0]
        return emb / emb.norm().clamp_min(1e-8)

    @torch.no_grad()
    def image_embeddings(self, frames: np.ndarray, chunk: int = 64) -> torch.Tensor:
        """Unit-norm embeddings ``[N, D]`` of uint8 frames ``[N, H, W, 3]``."""
        out = []
        for start in range(0, len(frames), chunk):
            pixels = self.processor(images=list(frames[start : start + chunk]), return_tensors="pt")
            emb = _features(self.model.get_image_features(pixel_values=pixels["pixel_values"].to(self.device)))
            out.append(emb / emb.norm(dim=-1, keepdim=True).clamp_min(1e-8))
        return torch.cat(out)

    def similarity(self, frames: np.ndarray, text_embedding: torch.Tensor) -> np.ndarray:
        """Cosine similarity ``[N]`` of each frame with a text embedding."""
        return (self.image_embeddings(frames) @ text_embedding).cpu().numpy().astype(np.float64)


def _features(output) -> torch.Tensor:
    """Projected embeddings: a tensor (transformers 4) or the output's ``pooler_output`` (transformers 5)."""
    return output if isinstance(output, torch.Tensor) else output.pooler_output
