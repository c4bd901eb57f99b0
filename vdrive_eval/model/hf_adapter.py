"""A Hugging Face ``transformers`` vision-language model as the VDRive VLA (the :class:`~vdrive_eval.model.vla.VLA`
protocol), fine-tuned through LoRA (``peft``).

Needs the ``hf`` extra (``pip install 'vdrive-eval[hf]'``: transformers, peft); only
:func:`vdrive_eval.model.models.build_vla` imports this module, when the config asks for ``vla.kind: hf``.

What the adapter does to the wrapped model

* **Vocabulary.** Every id of the run's :class:`~vdrive_eval.model.vla.TokenLayout` (scene codes, the
  steer / throttle / brake bins, the three commands, the x and y waypoint bins) becomes one new token
  (:func:`layout_token_names`: ``<vd_code_17>``, ``<vd_steer_3>``, ``<vd_cmd_left>``, ``<vd_wx_40>``,
  ...) plus two markers, ``<vd_prev>`` and ``<vd_out>``. With a tokenizer the names are added to it
  (``add_tokens``) and their ids read back; without one (a randomly initialised model in the tests)
  they take the ids after the model's vocabulary. The embeddings are resized to fit.
* **Prompt.** ``[image placeholders x frames] <vd_prev> steer throttle brake command <vd_out>``: the
  previous action as its bin tokens (the same bins as the output action) and the previous command,
  then the L output tokens in layout order, decoded left to right. ``image`` is ``[B, F*C, H, W]``
  in [0, 1], F frames stacked on the channels (current first; F = 1 is today's single image), each
  frame resized to the vision tower's square input and given its own block of placeholders, as
  multi-image VLMs take several images.
* **Constrained decoding per slot.** Slot ``l`` may only emit the ids of its range in the layout
  (:meth:`TokenLayout.allowed_mask`); its log-probabilities are normalised over that range, for
  training as for decoding. :meth:`HFVLA.predict` decodes greedily with the model's key-value
  cache; codes and the command are the argmax tokens, continuous values the layout's windowed
  expectation of each step's distribution (:meth:`TokenLayout.decode`).
* **LoRA.** ``peft`` LoRA on the language model's attention projections, the new token rows trained
  through ``trainable_token_indices`` (tied input / output embeddings share them; an untied head
  needs ``lm_head`` in ``modules_to_save``), and ``modules_to_save`` (default: the multi-modal
  projector) trained in full. Everything else is frozen.
* **The protocol.** ``score`` / ``token_loss`` / ``log_likelihood`` / ``reference_log_likelihood`` /
  ``start_preference_stage`` / ``decode`` take a :class:`~vdrive_eval.model.vla.VLABatch`, so the
  pipeline's stages train and run it exactly as they do :class:`~vdrive_eval.model.vla.CompactVLA`
  (``vla.kind: hf``; :func:`build_from_config` builds the model from the config section ``vla.hf``).
* **Reference for DPO without a second copy.** :meth:`HFVLA.reference_log_likelihood` runs the same
  weights with the adapter disabled. :meth:`HFVLA.start_preference_stage` merges the current adapter
  (the pre-training) into the base weights and attaches a fresh one, so that after it the
  adapter-disabled model *is* the pre-trained VLA, the reference DPO needs.

The ego-status token of :class:`~vdrive_eval.model.vla.CompactVLA` (an extension) is not offered:
``ego_status`` must be None.

Tested end to end (tests/model/test_hf_adapter.py) on a tiny randomly initialised LLaVA (a 1-layer
CLIP vision tower and a 2-layer Llama) built from configs in the test: no download, no network.
"""

from __future__ import annotations

import inspect
from contextlib import nullcontext
from typing import Any, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from vdrive_eval.model.dpo import DPOOutput, dpo_loss
from vdrive_eval.model.vla import COMMAND_NAMES, TokenLayout, TokenScores, VLABatch, VLAOutput

PREV_MARKER = "<vd_prev>"
OUT_MARKER = "<vd_out>"
#: default LoRA settings (peft ``LoraConfig`` keywords); ``target_modules`` is a regex over module names
DEFAULT_LORA: dict[str, Any] = {"r": 8, "lora_alpha": 16, "lora_dropout": 0.0,
                                "target_modules": r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj)"}


def layout_token_names(layout: TokenLayout) -> list[str]:
    """One token name per layout id, in id order (length ``layout.vocab_size``)."""
    names = [f"<vd_code_{k}>" for k in range(layout.codebook_size)]
    for part in ("steer", "throttle", "brake"):
        names += [f"<vd_{part}_{j}>" for j in range(layout.action_bins)]
    names += [f"<vd_cmd_{c}>" for c in COMMAND_NAMES]
    for axis in ("wx", "wy"):
        names += [f"<vd_{axis}_{j}>" for j in range(layout.waypoint_bins)]
    assert len(names) == layout.vocab_size
    return names


def action_tokens(layout: TokenLayout, action: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """Layout ids [B, 4] of an action [B, 3] (its bins, as :meth:`TokenLayout.encode`) and a command
    (one-hot [B, 3] or indices [B])."""
    slots = layout.slots()
    n = layout.n_codes
    out = []
    for j, (lo, hi) in enumerate(layout.value_ranges()[:3]):
        b = torch.round((action[:, j] - lo) / (hi - lo) * (layout.action_bins - 1)).clamp(0, layout.action_bins - 1)
        out.append(b.long() + slots[n + j][0])
    cmd = command.argmax(-1) if command.dim() == 2 else command
    out.append(cmd.long() + slots[n + 3][0])
    return torch.stack(out, dim=1)


def _per_channel(value) -> float | torch.Tensor:
    """A float, or [C, 1, 1] for one value per channel."""
    if isinstance(value, (int, float)):
        return float(value)
    return torch.tensor([float(v) for v in value]).reshape(-1, 1, 1)


class HFVLA(nn.Module):
    """A ``transformers`` vision-language model (LLaVA-style: ``forward(input_ids, pixel_values,
    attention_mask, ...)`` replacing the ``image_token_id`` placeholders by image features) behind
    the VLA protocol (module docstring).

    ``model``: the loaded or ``from_config`` model; ``layout``: the run's token layout; ``frames``:
    images per sample (stacked on the channels of ``image``); ``image_size`` / ``image_tokens``:
    the vision tower's square input side and features per image (read from a LLaVA config when
    omitted); ``tokenizer``: optional, receives the new tokens; ``lora``: peft ``LoraConfig``
    keywords over :data:`DEFAULT_LORA`; ``modules_to_save``: trained in full.
    """

    def __init__(self, model: nn.Module, layout: TokenLayout, *, frames: int = 1, image_size: int | None = None,
                 image_tokens: int | None = None, image_token_id: int | None = None, tokenizer: Any = None,
                 lora: dict | None = None, modules_to_save: Sequence[str] = ("multi_modal_projector",),
                 pixel_mean: float | Sequence[float] = 0.5, pixel_std: float | Sequence[float] = 0.5):
        super().__init__()
        from peft import LoraConfig, get_peft_model  # noqa: PLC0415

        cfg = model.config
        vision = getattr(cfg, "vision_config", None)
        self.layout = layout
        self.frames = int(frames)
        self.image_size = int(image_size or vision.image_size)
        if image_tokens is None:
            per_side = self.image_size // int(vision.patch_size)
            full = getattr(cfg, "vision_feature_select_strategy", "default") == "full"
            image_tokens = per_side * per_side + (1 if full else 0)
        self.image_tokens = int(image_tokens)
        if image_token_id is None:  # ``image_token_index`` in older LLaVA configs
            image_token_id = getattr(cfg, "image_token_id", None)
            image_token_id = cfg.image_token_index if image_token_id is None else image_token_id
        self.image_token_id = int(image_token_id)
        self.pixel_mean, self.pixel_std = _per_channel(pixel_mean), _per_channel(pixel_std)

        names = layout_token_names(layout) + [PREV_MARKER, OUT_MARKER]
        base_vocab = model.get_input_embeddings().num_embeddings
        if tokenizer is not None:
            tokenizer.add_tokens(names, special_tokens=True)
            ids = tokenizer.convert_tokens_to_ids(names)
            new_size = max(len(tokenizer), base_vocab)
        else:
            ids = list(range(base_vocab, base_vocab + len(names)))
            new_size = base_vocab + len(names)
        if len(set(ids)) != len(names) or self.image_token_id in ids:
            raise ValueError("the tokenizer did not give every VDRive token its own id")
        model.resize_token_embeddings(new_size)
        self.tokenizer = tokenizer
        self.register_buffer("layout_ids", torch.tensor(ids[:layout.vocab_size]), persistent=False)
        self.prev_id, self.out_id = ids[-2], ids[-1]
        self.register_buffer("allowed", layout.allowed_mask(), persistent=False)

        new_ids = sorted(i for i in ids if i >= base_vocab) or None  # tokens the tokenizer already had stay as they are
        self.lora_config = LoraConfig(**{**DEFAULT_LORA, **(lora or {})}, trainable_token_indices=new_ids,
                                      modules_to_save=list(modules_to_save) or None)
        # the key-value cache keyword: ``cache`` in transformers >= 5.x, ``past_key_values`` before
        self._cache_kw = "cache" if "cache" in inspect.signature(type(model).forward).parameters else "past_key_values"
        self.model = get_peft_model(model, self.lora_config)

    # ------------------------------------------------------------------ inputs

    def pixel_values(self, image: torch.Tensor) -> torch.Tensor:
        """``[B, F*C, H, W]`` in [0, 1] -> ``[B*F, C, S, S]`` normalised, sample-major (the order the
        placeholders of :meth:`prompt` are filled in)."""
        b, fc, h, w = image.shape
        if fc % self.frames:
            raise ValueError(f"image has {fc} channels, not a multiple of frames={self.frames}")
        x = image.reshape(b * self.frames, fc // self.frames, h, w)
        x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", antialias=True,
                          align_corners=False)
        dtype = next(self.model.parameters()).dtype
        mean, std = (v if isinstance(v, float) else v.to(x.device) for v in (self.pixel_mean, self.pixel_std))
        return ((x - mean) / std).to(dtype)

    def prompt(self, prev_action: torch.Tensor, prev_command: torch.Tensor) -> torch.Tensor:
        """Model ids [B, P]: image placeholders, ``<vd_prev>``, the previous action and command, ``<vd_out>``."""
        b = prev_action.shape[0]
        dev = prev_action.device
        img = torch.full((b, self.frames * self.image_tokens), self.image_token_id, dtype=torch.long, device=dev)
        ego = self.layout_ids[action_tokens(self.layout, prev_action.float(), prev_command)]
        marks = [torch.full((b, 1), i, dtype=torch.long, device=dev) for i in (self.prev_id, self.out_id)]
        return torch.cat([img, marks[0], ego, marks[1]], dim=1)

    @staticmethod
    def _no_ego_status(ego_status) -> None:
        if ego_status is not None:
            raise ValueError("the Hugging Face VLA adapter takes no ego-status input (an extension of CompactVLA)")

    # ------------------------------------------------------------------ training side

    def slot_logits(self, image, prev_action, prev_command, tokens: torch.Tensor, ego_status=None,
                    reference: bool = False) -> torch.Tensor:
        """Teacher-forced logits [B, L, V_layout] of the layout ids, ``-inf`` outside each slot's range.

        ``tokens`` [B, L] layout ids (the output whose likelihood is wanted). ``reference``: with the
        adapter disabled (the frozen base weights).
        """
        self._no_ego_status(ego_status)
        p = self.prompt(prev_action, prev_command)
        ids = torch.cat([p, self.layout_ids[tokens[:, :-1]]], dim=1)
        ctx = self.model.disable_adapter() if reference else nullcontext()
        with ctx:
            out = self.model(input_ids=ids, pixel_values=self.pixel_values(image),
                             attention_mask=torch.ones_like(ids), use_cache=False)
        logits = out.logits[:, p.shape[1] - 1:, :].float()  # position j predicts token j + 1
        return logits[..., self.layout_ids].masked_fill(~self.allowed, float("-inf"))

    def token_log_probs(self, image, prev_action, prev_command, tokens: torch.Tensor, ego_status=None,
                        reference: bool = False) -> torch.Tensor:
        """Log-probability [B, L] of each target token, normalised over its slot's range."""
        logp = self.slot_logits(image, prev_action, prev_command, tokens, ego_status, reference).log_softmax(-1)
        return logp.gather(-1, tokens[..., None]).squeeze(-1)

    # ------------------------------------------------------------------ the VLA protocol (batch in)

    def score(self, batch: VLABatch, outputs: Sequence[torch.Tensor], sigma_bins: float | None = 0.0) -> TokenScores:
        """Teacher-forced token log-probs [B, L] of each of ``outputs`` (one pass each: the output is
        the decoder's input) and the soft-target cross-entropy of ``outputs[0]`` (None for ``sigma_bins`` None)."""
        args = (batch.image, batch.prev_action, batch.prev_command)
        log_probs, loss = [], None
        for i, tokens in enumerate(outputs):
            logp = self.slot_logits(*args, tokens, batch.ego_status).log_softmax(-1).masked_fill(~self.allowed, 0.0)
            log_probs.append(logp.gather(-1, tokens[..., None]).squeeze(-1))
            if i == 0 and sigma_bins is not None:
                loss = -(self.layout.soft_targets(tokens, sigma_bins) * logp).sum(-1).mean()
        return TokenScores(tuple(log_probs), loss)

    def log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        """Sequence log-likelihood [B] (sum of the token log-probs), with the adapter: the policy."""
        return self.score(batch, [tokens], None).log_likelihood(0)

    @torch.no_grad()
    def reference_log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        """Sequence log-likelihood [B] with the adapter disabled: DPO's reference, no second copy."""
        return self.token_log_probs(batch.image, batch.prev_action, batch.prev_command, tokens, batch.ego_status,
                                    reference=True).sum(-1)

    def token_loss(self, batch: VLABatch, targets: torch.Tensor, sigma_bins: float = 0.0) -> torch.Tensor:
        """Pre-training loss: cross-entropy against :meth:`TokenLayout.soft_targets` (one-hot at 0),
        mean over slots and samples."""
        return self.score(batch, [targets], sigma_bins).loss

    def preference_loss(self, batch: VLABatch, chosen: torch.Tensor, rejected: torch.Tensor,
                        beta: float = 0.1) -> DPOOutput:
        """DPO (:func:`vdrive_eval.model.dpo.dpo_loss`) of chosen vs rejected tokens [B, L] against the
        adapter-disabled reference."""
        scores = self.score(batch, [chosen, rejected], None)
        return dpo_loss(scores.log_likelihood(0), scores.log_likelihood(1),
                        self.reference_log_likelihood(batch, chosen), self.reference_log_likelihood(batch, rejected),
                        beta)

    def start_preference_stage(self) -> None:
        """Merge the adapter trained so far into the base weights and attach a fresh one (its LoRA
        update starts at zero), so the adapter-disabled model is the pre-trained VLA."""
        from peft import get_peft_model  # noqa: PLC0415

        base = self.model.merge_and_unload()
        self.model = get_peft_model(base, self.lora_config)

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.model.parameters() if p.requires_grad]

    # ------------------------------------------------------------------ inference

    @torch.no_grad()
    def decode_tokens(self, image, prev_action, prev_command, ego_status=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Greedy constrained decoding with the key-value cache: layout ids [B, L] and each step's
        masked logits [B, L, V_layout]."""
        self._no_ego_status(ego_status)
        p = self.prompt(prev_action, prev_command)
        mask = torch.ones_like(p)
        out = self.model(input_ids=p, pixel_values=self.pixel_values(image), attention_mask=mask, use_cache=True)
        steps, chosen = [], []
        for slot in range(self.layout.length):
            logits = out.logits[:, -1, :].float()[:, self.layout_ids].masked_fill(~self.allowed[slot], float("-inf"))
            tok = logits.argmax(-1)
            steps.append(logits)
            chosen.append(tok)
            if slot + 1 == self.layout.length:
                break
            mask = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
            cache = getattr(out, "cache", None)
            cache = cache if cache is not None else out.past_key_values
            out = self.model(input_ids=self.layout_ids[tok][:, None], attention_mask=mask, use_cache=True,
                             **{self._cache_kw: cache})
        return torch.stack(chosen, dim=1), torch.stack(steps, dim=1)

    @torch.no_grad()
    def decode(self, batch: VLABatch) -> VLAOutput:
        """The VLA protocol's constrained decoding: codes and command by argmax, values by the
        windowed expectation of each step's distribution."""
        _, logits = self.decode_tokens(batch.image, batch.prev_action, batch.prev_command, batch.ego_status)
        return self.layout.decode(logits)

    @torch.no_grad()
    def predict(self, image, prev_action, prev_command, ego_status=None) -> VLAOutput:
        """:meth:`decode` of the tensors given one by one."""
        return self.decode(VLABatch(image, prev_action, prev_command, ego_status))


def random_model(hf: dict, layout: TokenLayout, frames: int = 1, channels: int = 3) -> tuple[nn.Module, int]:
    """A randomly initialised LLaVA (CLIP vision tower, Llama language model) from the config section
    ``vla.hf`` and its image features per frame. ``base_vocab``: the language model's own vocabulary
    (its last id is the image placeholder); the position table fits the prompt and the L outputs."""
    from transformers import CLIPVisionConfig, LlamaConfig, LlavaConfig, LlavaForConditionalGeneration  # noqa: PLC0415

    image_tokens = (hf["image_size"] // hf["patch_size"]) ** 2  # "default" features: the CLS one dropped
    positions = frames * image_tokens + 6 + layout.length
    text = LlamaConfig(vocab_size=hf["base_vocab"], hidden_size=hf["text_hidden"],
                       intermediate_size=hf["text_intermediate"], num_hidden_layers=hf["text_layers"],
                       num_attention_heads=hf["text_heads"], num_key_value_heads=hf["text_kv_heads"],
                       max_position_embeddings=positions, tie_word_embeddings=True,
                       initializer_range=hf["init_range"])
    vision = CLIPVisionConfig(hidden_size=hf["vision_hidden"], intermediate_size=hf["vision_intermediate"],
                              num_hidden_layers=hf["vision_layers"], num_attention_heads=hf["vision_heads"],
                              image_size=hf["image_size"], patch_size=hf["patch_size"], num_channels=channels,
                              projection_dim=hf["vision_hidden"], initializer_range=hf["init_range"])
    cfg = LlavaConfig(vision_config=vision, text_config=text, image_token_id=hf["base_vocab"] - 1,
                      vision_feature_select_strategy="default", vision_feature_layer=-1, tie_word_embeddings=True)
    return LlavaForConditionalGeneration(cfg).eval(), image_tokens


def load_pretrained(folder: str, channels: int = 3) -> tuple[nn.Module, Any, dict]:
    """A LLaVA-style model saved with ``save_pretrained`` in the local ``folder`` (nothing is
    downloaded): weights from ``*.safetensors`` only (pickled weights are refused: reading them can
    run code), no remote code; its tokenizer when the folder has one; the processor's
    ``image_mean`` / ``image_std`` when it has a ``preprocessor_config.json``."""
    import json  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from transformers import AutoModelForImageTextToText, AutoTokenizer  # noqa: PLC0415

    from vdrive_eval.errors import input_error  # noqa: PLC0415

    path = Path(folder)
    if not (path / "config.json").is_file():
        raise input_error("config key 'vla.hf.pretrained': no config.json (a save_pretrained folder is expected)",
                          path)
    if not any(path.glob("*.safetensors")):
        raise input_error("config key 'vla.hf.pretrained': no .safetensors weights (pickled weights are refused: "
                          "reading them can run code)", path)
    try:
        model = AutoModelForImageTextToText.from_pretrained(path, local_files_only=True, use_safetensors=True,
                                                            trust_remote_code=False)
    except (OSError, ValueError, KeyError) as exc:
        raise input_error(f"config key 'vla.hf.pretrained': cannot load the model ({exc})", path) from None
    vision = getattr(model.config, "vision_config", None)
    if vision is None or int(getattr(vision, "num_channels", channels)) != channels:
        raise input_error(f"config key 'vla.hf.pretrained': the vision tower takes "
                          f"{getattr(vision, 'num_channels', '?')} channels per image, the data have {channels}", path)
    tokenizer = None
    if (path / "tokenizer.json").is_file() or (path / "tokenizer_config.json").is_file():
        tokenizer = AutoTokenizer.from_pretrained(path, local_files_only=True, trust_remote_code=False)
    norm = {}
    proc = path / "preprocessor_config.json"
    if proc.is_file():
        spec = json.loads(proc.read_text(encoding="utf-8"))
        for key, kw in (("image_mean", "pixel_mean"), ("image_std", "pixel_std")):
            if key in spec:
                norm[kw] = spec[key]
    return model.eval(), tokenizer, norm


def build_from_config(hf: dict, layout: TokenLayout, frames: int = 1, channels: int = 3) -> HFVLA:
    """:class:`HFVLA` for the config section ``vla.hf``: the model in the local folder
    ``pretrained`` (:func:`load_pretrained`), or with ``pretrained`` empty a randomly initialised one
    (:func:`random_model`). Nothing is downloaded."""
    lora = {"r": hf["lora_r"], "lora_alpha": hf["lora_alpha"]}
    if hf["pretrained"]:
        model, tokenizer, norm = load_pretrained(hf["pretrained"], channels)
        return HFVLA(model, layout, frames=frames, tokenizer=tokenizer, lora=lora, **norm)
    model, image_tokens = random_model(hf, layout, frames, channels)
    return HFVLA(model, layout, frames=frames, image_tokens=image_tokens, lora=lora)
