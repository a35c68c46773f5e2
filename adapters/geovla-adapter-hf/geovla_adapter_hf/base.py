"""What every Hugging Face vision-language backbone family shares: prompts, hidden states, pooling, QA loss, I/O.

A family (see :mod:`geovla_adapter_hf.families`) only says how images become the model's vision
inputs, how many placeholder tokens one image takes, which tokens are E_v(I), and where its vision
encoder and LLM blocks live. Everything else (chat template, padding, the answer-only loss,
``save_pretrained`` / ``from_pretrained``) is here.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar, Sequence

import torch
from torch import nn

from geovla_core import BackboneOutput, ConfigError, LoraTargets, ValidationError

from .images import ImageSpec, check_images, read_preprocessor_config

META_FILE = "geovla_backbone.json"
FORMAT_VERSION = 1
_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


def parse_dtype(value: Any) -> torch.dtype:
    if isinstance(value, torch.dtype):
        return value
    if value not in _DTYPES:
        raise ConfigError(f"dtype must be one of {', '.join(_DTYPES)}, got {value!r}")
    return _DTYPES[value]


class HFBackbone(nn.Module):
    """Phi for one ``transformers`` ``*ForConditionalGeneration`` model and its tokenizer.

    Arguments:
        model: the Hugging Face model (kept as ``self.model``; LoRA target names are relative to this object).
        tokenizer: its tokenizer, with a chat template.
        image: target size and normalisation of the vision input.
        hidden_layer: which LLM layer F comes from (``-1``: the last, after the final norm).
        add_generation_prompt: end the driving prompt with the assistant turn opener, as at inference.
        vision_pool: Pool of E_v(I) for stage 1's contrastive head. ``"mean"`` (the default): the mean of
            the vision tokens. ``"grid"``: the patch tokens laid out on their spatial grid, averaged over
            ``pool_grid`` (rows, cols) equal cells and the cell means concatenated, so
            ``vision_feature_dim`` is ``hidden * rows * cols``. Still a pooling of the token sequence, but
            it keeps coarse layout (where the road, lane lines and kerbs are), which a plain mean of a
            small random tower washes out: its mean-pooled features are nearly collinear across images.
        pool_grid: (rows, cols) of the ``grid`` pooling; an int is a square grid.
    """

    family: ClassVar[str] = ""
    model_class: ClassVar[type] = nn.Module
    placeholder: ClassVar[str] = "<image>"  # what the chat template writes for one image
    image_token: ClassVar[str] = "<image>"  # the token repeated once per image feature
    vision_root: ClassVar[str] = ""  # module (relative to the HF model) holding the vision blocks
    llm_root: ClassVar[str] = "model.language_model.layers"
    # the optional LLM-decoding capability (geovla_core.backbones.LanguageModelBackbone): its LLM continues
    # the prompt with 1-D RoPE positions; a family whose positions are not (M-RoPE) sets False and says why
    lm_decoding: ClassVar[bool] = True
    lm_decoding_reason: ClassVar[str | None] = None

    def __init__(self, model: nn.Module, tokenizer: Any, image: ImageSpec, *, hidden_layer: int = -1,
                 add_generation_prompt: bool = True, vision_pool: str = "mean",
                 pool_grid: int | Sequence[int] = (2, 2)):
        super().__init__()
        self.model = model
        self.tokenizer = tokenizer
        self.image_spec = image
        self.hidden_layer = int(hidden_layer)
        self.add_generation_prompt = bool(add_generation_prompt)
        self.vision_pool, self.pool_grid = _check_pool(vision_pool, pool_grid, self.family)
        text_cfg = model.config.get_text_config()
        self.hidden_size = int(text_cfg.hidden_size)
        self.text_feature_dim = self.hidden_size
        self.vision_feature_dim = self._vision_dim() * (self.pool_grid[0] * self.pool_grid[1]
                                                        if self.vision_pool == "grid" else 1)
        if tokenizer.pad_token_id is None:
            raise ValidationError(f"{self.family}: the tokenizer has no pad token; set tokenizer.pad_token")
        if getattr(tokenizer, "chat_template", None) is None:
            raise ValidationError(f"{self.family}: the tokenizer has no chat template")
        self.image_token_id = self._token_id(self.image_token)
        self._answer_suffix = self._find_answer_suffix()

    # ------------------------------------------------------------------ family hooks
    def _vision_dim(self) -> int:
        raise NotImplementedError

    def _tokens_per_image(self) -> int:
        raise NotImplementedError

    def _vision_inputs(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Keyword arguments of the HF model's forward that carry the images."""
        raise NotImplementedError

    def _vision_tokens(self, images: torch.Tensor) -> torch.Tensor:
        """E_v(I): the vision encoder's output tokens, ``(B, N, vision_feature_dim)``."""
        raise NotImplementedError

    def _token_grid(self) -> tuple[int, int]:
        """(rows, cols) of the patch tokens at the end of :meth:`_vision_tokens` (raster order), for ``grid`` pooling."""
        raise NotImplementedError

    def _expand_placeholder(self, n: int) -> str:
        return self.image_token * n

    def _extra_inputs(self, input_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {}

    @classmethod
    def default_image_spec(cls, model_config: Any, processor: dict[str, Any]) -> ImageSpec:
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.model.parameters()).dtype

    def _token_id(self, token: str) -> int:
        tid = self.tokenizer.convert_tokens_to_ids(token)
        if tid is None or tid == self.tokenizer.unk_token_id or tid >= self.model.config.get_text_config().vocab_size:
            raise ValidationError(f"{self.family}: the tokenizer has no token {token!r} inside the model's vocabulary")
        return int(tid)

    def _messages(self, text: str, answer: str | None = None) -> list[dict[str, Any]]:
        body = text.replace("<image>", "").lstrip("\n") if "<image>" in text else text
        user = {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": body}]}
        if answer is None:
            return [user]
        return [user, {"role": "assistant", "content": [{"type": "text", "text": answer}]}]

    def _render(self, text: str, add_generation_prompt: bool) -> str:
        rendered = self.tokenizer.apply_chat_template(
            self._messages(text), tokenize=False, add_generation_prompt=add_generation_prompt)
        if self.placeholder not in rendered:
            raise ValidationError(f"{self.family}: the chat template wrote no image placeholder {self.placeholder!r}")
        return rendered.replace(self.placeholder, self._expand_placeholder(self._tokens_per_image()), 1)

    def _find_answer_suffix(self) -> str:
        """What the chat template writes after an assistant answer (end-of-turn), learnt as part of the answer."""
        probe = "ANSWER_PROBE"
        prefix = self.tokenizer.apply_chat_template(self._messages("q"), tokenize=False, add_generation_prompt=True)
        full = self.tokenizer.apply_chat_template(self._messages("q", probe), tokenize=False)
        if full.startswith(prefix) and probe in full[len(prefix):]:
            return full[len(prefix):].split(probe, 1)[1].rstrip("\n")
        return self.tokenizer.eos_token or ""

    def _ids(self, text: str) -> list[int]:
        return self.tokenizer(text, add_special_tokens=False)["input_ids"]

    def _pad(self, seqs: list[list[int]], fill: int) -> torch.Tensor:
        width = max(len(s) for s in seqs)
        out = torch.full((len(seqs), width), fill, dtype=torch.long)
        for i, s in enumerate(seqs):
            out[i, : len(s)] = torch.tensor(s, dtype=torch.long)
        return out.to(self.device)

    def _batch(self, prompts: Sequence[str], answers: Sequence[str] | None, add_generation_prompt: bool):
        ids, labels = [], []
        n_img = self._tokens_per_image()
        for i, p in enumerate(prompts):
            prompt_ids = self._ids(self._render(p, add_generation_prompt))
            if prompt_ids.count(self.image_token_id) != n_img:
                raise ValidationError(f"{self.family}: prompt {i} holds {prompt_ids.count(self.image_token_id)} image "
                                      f"tokens, expected {n_img} (does the text contain {self.image_token!r}?)")
            answer_ids = [] if answers is None else self._ids(answers[i] + self._answer_suffix)
            ids.append(prompt_ids + answer_ids)
            labels.append([-100] * len(prompt_ids) + answer_ids)
        input_ids = self._pad(ids, self.tokenizer.pad_token_id)
        mask = self._pad([[1] * len(s) for s in ids], 0)
        return input_ids, mask, (self._pad(labels, -100) if answers is not None else None)

    def _check_batch(self, images: torch.Tensor, texts: Sequence[str], what: str) -> None:
        check_images(images)
        if isinstance(texts, str) or len(texts) != images.shape[0]:
            n = 1 if isinstance(texts, str) else len(texts)
            raise ValidationError(f"{self.family}: {images.shape[0]} images but {n} {what}; pass one per image")

    def _run(self, images: torch.Tensor, input_ids: torch.Tensor, mask: torch.Tensor, all_layers: bool):
        return self.model.model(
            input_ids=input_ids, attention_mask=mask, output_hidden_states=all_layers, use_cache=False,
            **self._vision_inputs(images), **self._extra_inputs(input_ids))

    def _select(self, out: Any) -> torch.Tensor:
        return out.last_hidden_state if self.hidden_layer == -1 else out.hidden_states[self.hidden_layer]

    # ------------------------------------------------------------------ the Backbone contract
    def encode(self, images: torch.Tensor, prompts: Sequence[str]) -> BackboneOutput:
        """F = Phi(I, P) for a batch: the chosen layer's hidden states over image and prompt tokens."""
        self._check_batch(images, prompts, "prompts")
        input_ids, mask, _ = self._batch(prompts, None, self.add_generation_prompt)
        seen: dict[str, torch.Tensor] = {}

        def keep_inputs(module: nn.Module, args: tuple, kwargs: dict) -> None:  # the LLM's input sequence
            seen["inputs_embeds"] = kwargs.get("inputs_embeds")

        hook = self._lm().register_forward_pre_hook(keep_inputs, with_kwargs=True) if self.lm_decoding else None
        try:
            out = self._run(images, input_ids, mask, all_layers=self.hidden_layer != -1)
        finally:
            if hook is not None:
                hook.remove()
        return BackboneOutput(hidden_states=self._select(out), attention_mask=mask, lm_inputs=seen.get("inputs_embeds"))

    # ------------------------------------------------------------------ optional: the LLM decodes
    def _lm(self) -> nn.Module:
        return self.model.model.language_model

    @property
    def lm_vocab_size(self) -> int:
        return int(self.lm_input_embeddings().weight.shape[0])

    def lm_input_embeddings(self) -> nn.Module:
        """The LLM's input embedding table."""
        return self.model.get_input_embeddings()

    def lm_output_embeddings(self) -> nn.Module:
        """The LLM's head (hidden states after the final norm -> vocabulary logits)."""
        return self.model.get_output_embeddings()

    def lm_forward(self, inputs_embeds: torch.Tensor, attention_mask: torch.Tensor, position_ids: torch.Tensor,
                   past_key_values: Any = None, use_cache: bool = False) -> tuple[torch.Tensor, Any]:
        """The LLM's layers on ``inputs_embeds`` (continuing a cached prefix when ``past_key_values`` is given);
        ``(hidden states after the final norm, key/value cache or None)``."""
        if not self.lm_decoding:
            raise ValidationError(f"{self.family}: the LLM cannot continue the prompt ({self.lm_decoding_reason})")
        lm = self._lm()
        out = lm(inputs_embeds=inputs_embeds.to(self.dtype), attention_mask=attention_mask, position_ids=position_ids,
                 use_cache=use_cache, **{_cache_argument(lm): past_key_values})
        if not use_cache:
            return out.last_hidden_state, None
        cache = getattr(out, "cache", None)
        return out.last_hidden_state, getattr(out, "past_key_values", None) if cache is None else cache

    def pool_vision(self, images: torch.Tensor) -> torch.Tensor:
        """Pool(E_v(I)): mean of the vision encoder's output tokens (all valid: images have a fixed size),
        or with ``vision_pool="grid"`` the concatenated means over a coarse spatial grid of the patch tokens."""
        check_images(images)
        tokens = self._vision_tokens(images)
        if self.vision_pool == "mean":
            return tokens.mean(dim=1)
        rows, cols = self._token_grid()
        gr, gc = self.pool_grid
        if rows < gr or cols < gc:
            raise ValidationError(f"{self.family}: pool_grid {gr}x{gc} is finer than the {rows}x{cols} token grid")
        patches = tokens[:, tokens.shape[1] - rows * cols:]  # a leading CLS token, if kept, is not on the grid
        grid = patches.transpose(1, 2).reshape(tokens.shape[0], tokens.shape[2], rows, cols)
        # adaptive pooling: equal cells when the grid divides, else PyTorch's overlapping-bin rule
        return nn.functional.adaptive_avg_pool2d(grid, (gr, gc)).flatten(1)

    def pool_text(self, texts: Sequence[str]) -> torch.Tensor:
        """Pool(E_l(T)): the LLM on the text alone, mean of the chosen layer over non-padding tokens."""
        if isinstance(texts, str) or len(texts) == 0:
            raise ValidationError(f"{self.family}: pool_text takes a non-empty list of strings")
        ids = [self._ids(t) or [self.tokenizer.pad_token_id] for t in texts]
        input_ids = self._pad(ids, self.tokenizer.pad_token_id)
        mask = self._pad([[1] * len(s) for s in ids], 0)
        out = self.model.model.language_model(input_ids=input_ids, attention_mask=mask, use_cache=False,
                                              output_hidden_states=self.hidden_layer != -1)
        return BackboneOutput(self._select(out), mask).mean_pool()

    def qa_loss_terms(self, images: torch.Tensor, questions: Sequence[str],
                      answers: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """(sum of answer-token negative log-likelihoods, number of answer tokens), so callers can
        normalise over a whole (distributed) batch as appendix D does."""
        self._check_batch(images, questions, "questions")
        if isinstance(answers, str) or len(answers) != len(questions):
            raise ValidationError(f"{self.family}: {len(questions)} questions but {len(answers)} answers")
        input_ids, mask, labels = self._batch(questions, answers, add_generation_prompt=True)
        hidden = self._run(images, input_ids, mask, all_layers=False).last_hidden_state
        target = labels[:, 1:]
        keep = target != -100
        logits = self.model.get_output_embeddings()(hidden[:, :-1][keep])
        nll = nn.functional.cross_entropy(logits.float(), target[keep], reduction="sum")
        return nll, keep.sum()

    def qa_loss(self, images: torch.Tensor, questions: Sequence[str], answers: Sequence[str]) -> torch.Tensor:
        """Autoregressive loss on answer tokens only, divided by the batch's total number of answer tokens."""
        total, count = self.qa_loss_terms(images, questions, answers)
        return total / count.clamp_min(1)

    @torch.no_grad()
    def generate_answers(self, images: torch.Tensor, questions: Sequence[str], max_new_tokens: int = 48) -> list[str]:
        """Greedy answers to ``questions`` about ``images`` (one per image), decoded to text, stopping at the
        chat template's end of turn (the probe of appendix C reads these)."""
        self._check_batch(images, questions, "questions")
        input_ids, mask, _ = self._batch(questions, None, add_generation_prompt=True)
        lengths = mask.sum(1)
        stop_ids = {int(i) for i in self._ids(self._answer_suffix.strip())[:1]} | {int(self.tokenizer.eos_token_id)}
        new: list[list[int]] = [[] for _ in questions]
        done = torch.zeros(len(questions), dtype=torch.bool)
        rows = torch.arange(len(questions), device=input_ids.device)
        banned = sorted({self.image_token_id, int(self.tokenizer.pad_token_id)}
                        | {int(i) for i in self.tokenizer.all_special_ids} - stop_ids)
        for _ in range(int(max_new_tokens)):
            width = int(lengths.max()) + 1
            if input_ids.shape[1] < width:  # room for one more token per row (right padding)
                pad = torch.full((len(questions), width - input_ids.shape[1]), self.tokenizer.pad_token_id,
                                 dtype=input_ids.dtype, device=input_ids.device)
                input_ids, mask = torch.cat([input_ids, pad], 1), torch.cat([mask, torch.zeros_like(pad)], 1)
            hidden = self._run(images, input_ids, mask, all_layers=False).last_hidden_state
            logits = self.model.get_output_embeddings()(hidden[rows, lengths - 1])
            logits[:, banned] = float("-inf")  # an image or pad token in the answer would break the next forward
            token = logits.argmax(-1)
            for i in range(len(questions)):
                if not done[i]:
                    t = int(token[i])
                    if t in stop_ids:
                        done[i] = True
                    else:
                        new[i].append(t)
            if bool(done.all()):
                break
            input_ids[rows, lengths] = token
            mask[rows, lengths] = 1
            lengths = lengths + 1
        return [self.tokenizer.decode(ids, skip_special_tokens=True).strip() for ids in new]

    def lora_targets(self) -> LoraTargets:
        """Full names (relative to this backbone) of the ``nn.Linear`` layers in the vision and LLM blocks."""
        def linears(root: str) -> list[str]:
            base = self.model.get_submodule(root)
            return [f"model.{root}.{n}" for n, m in base.named_modules() if isinstance(m, nn.Linear)]
        return LoraTargets(vision=linears(self.vision_root), llm=linears(self.llm_root))

    # ------------------------------------------------------------------ I/O
    def geovla_meta(self) -> dict[str, Any]:
        return {"family": self.family, "format_version": FORMAT_VERSION, "image": self.image_spec.to_json(),
                "hidden_layer": self.hidden_layer, "add_generation_prompt": self.add_generation_prompt,
                "vision_pool": self.vision_pool, "pool_grid": list(self.pool_grid)}

    def save_pretrained(self, directory: str | Path) -> Path:
        """Model weights (safetensors), tokenizer and ``geovla_backbone.json`` naming the family."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.model.save_pretrained(out)
        self.tokenizer.save_pretrained(out)
        (out / META_FILE).write_text(json.dumps(self.geovla_meta(), indent=2) + "\n", encoding="utf-8")
        return out

    @classmethod
    def from_pretrained(cls, directory: str | Path, *, dtype: Any = "float32", device: str | None = None,
                        **options: Any) -> "HFBackbone":
        """Load from a local directory (a ``save_pretrained`` output or a plain Hugging Face checkpoint)."""
        from transformers import AutoTokenizer

        path = Path(directory)
        if not (path / "config.json").is_file():
            raise ValidationError(f"{path}: not a model directory (no config.json)")
        meta = read_meta(path) or {}
        if meta and meta.get("family") != cls.family:
            raise ValidationError(f"{path / META_FILE}: family '{meta.get('family')}' is not '{cls.family}'")
        model = cls.model_class.from_pretrained(path, dtype=parse_dtype(dtype))
        tokenizer = AutoTokenizer.from_pretrained(path)
        image = ImageSpec.from_json(meta["image"]) if "image" in meta else cls.default_image_spec(
            model.config, read_preprocessor_config(path))
        kwargs = {k: meta[k] for k in BACKBONE_OPTIONS if k in meta}
        kwargs.update(options)
        backbone = cls(model, tokenizer, image, **kwargs)
        return backbone.to(device) if device else backbone


def _cache_argument(lm: nn.Module) -> str:
    """The name a ``transformers`` LLM's forward gives its key/value cache (``cache`` since v5, else ``past_key_values``)."""
    import inspect

    return "cache" if "cache" in inspect.signature(lm.forward).parameters else "past_key_values"


BACKBONE_OPTIONS = ("hidden_layer", "add_generation_prompt", "vision_pool", "pool_grid")
VISION_POOLS = ("mean", "grid")


def _check_pool(vision_pool: str, pool_grid: int | Sequence[int], family: str) -> tuple[str, tuple[int, int]]:
    if vision_pool not in VISION_POOLS:
        raise ConfigError(f"{family}: vision_pool must be one of {', '.join(VISION_POOLS)}, got {vision_pool!r}")
    grid = (pool_grid, pool_grid) if isinstance(pool_grid, int) else tuple(pool_grid)
    if len(grid) != 2 or not all(isinstance(g, int) and g >= 1 for g in grid):
        raise ConfigError(f"{family}: pool_grid must be a positive int or [rows, cols], got {pool_grid!r}")
    return vision_pool, (int(grid[0]), int(grid[1]))


def read_meta(path: Path) -> dict[str, Any] | None:
    """The ``geovla_backbone.json`` of a directory, or None; a clear error if it is broken."""
    file = Path(path) / META_FILE
    if not file.is_file():
        return None
    try:
        meta = json.loads(file.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValidationError(f"{file}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("family"), str):
        raise ValidationError(f"{file}: field 'family' (a string naming the backbone family) is missing")
    return meta
