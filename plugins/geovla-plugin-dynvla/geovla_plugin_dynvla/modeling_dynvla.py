"""The DynVLA-style action decoder: FAST action tokens decoded autoregressively from the backbone.

Sequence fed to a causal transformer decoder that cross-attends to the backbone tokens F::

    [history] [ego state] [command] ([CV DC_x] [CV DC_y])  <BOA> a_1 ... a_L <EOA>

(the two constant-velocity symbols only with ``cv_prefix``, geovla's addition). Training is next-token
cross-entropy on ``a_1 .. a_L <EOA>`` (the conditioning prefix is never a target). Inference decodes
until the model emits ``<EOA>`` (coefficients after it are zero, see the tokenizer); a token is allowed
only if it fits in the ``3 n`` coefficients still free, and once none are free ``<EOA>`` is the only
choice, so the result is always a finite trajectory. Decoding keeps a key/value cache (``use_cache``,
the same outputs as recomputing the whole sequence every step).

The layers are pre-norm: LayerNorm + GELU feed-forward by default, RMSNorm + SwiGLU
(``ffn_type="swiglu"``, ``ffn_dim`` the SwiGLU width as in Llama/Emu3) in the original preset.

With ``decode_with_backbone`` the VLM itself decodes, as in DynVLA (and openpi's pi0-FAST): the backbone's
LLM continues the prompt's own sequence (``BackboneOutput.lm_inputs``, image and prompt tokens) with the
conditioning prefix and the token sequence above, through its own layers, final norm and rotary positions,
with its key/value cache. The action, special and dynamics tokens are new rows of the LLM's vocabulary:
id ``lm_vocab_size + i`` for this decoder's token ``i``, its input embedding and LM-head row held here
(``embed_rows``, ``head_rows``) so that the backbone's own weights stay untouched (Geo-VLA's stage 2 trains
only the decoder's parameters psi: these rows and the conditioning MLPs). The training loss is the
cross-entropy over the whole extended vocabulary (the backbone's frozen LM-head rows included); decoding
masks the backbone's rows (no text token is ever allowed), which equals computing only the new rows' logits.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from geovla_core import BackboneOutput, ConfigError, ValidationError, require_lm_decoding

from .configuration_dynvla import DynVLAConfig
from .processing_dynvla import FASTActionTokenizer, cot_sequence

#: special tokens after the action vocabulary, in this order
SPECIALS = ("<PAD>", "<BOA>", "<EOA>", "<BOD>", "<EOD>")


def _mlp(d_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d), nn.GELU(), nn.Linear(d, d))


class FeedForward(nn.Module):
    def __init__(self, d: int, hidden: int, kind: str, dropout: float) -> None:
        super().__init__()
        self.kind = kind
        if kind == "swiglu":
            self.gate, self.up = nn.Linear(d, hidden, bias=False), nn.Linear(d, hidden, bias=False)
            self.down = nn.Linear(hidden, d, bias=False)
        else:
            self.fc1, self.fc2 = nn.Linear(d, hidden), nn.Linear(hidden, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "swiglu":
            return self.drop(self.down(F.silu(self.gate(x)) * self.up(x)))
        return self.drop(self.fc2(F.gelu(self.fc1(x))))


class Attention(nn.Module):
    def __init__(self, d: int, heads: int, bias: bool) -> None:
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v, self.o = (nn.Linear(d, d, bias=bias) for _ in range(4))

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def kv(self, src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._split(self.k(src)), self._split(self.v(src))

    def attend(self, x: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None = None,
               causal: bool = False) -> torch.Tensor:
        a = F.scaled_dot_product_attention(self._split(self.q(x)), k, v, attn_mask=mask, is_causal=causal)
        return self.o(a.transpose(1, 2).flatten(2))


class DecoderLayer(nn.Module):
    """Pre-norm: causal self-attention (with an optional key/value cache), cross-attention to F, feed-forward."""

    def __init__(self, config: DynVLAConfig) -> None:
        super().__init__()
        d, llama = config.d_model, config.ffn_type == "swiglu"
        norm = (lambda: nn.RMSNorm(d, eps=1e-6)) if llama else (lambda: nn.LayerNorm(d))
        self.norm1, self.norm2, self.norm3 = norm(), norm(), norm()
        self.self_attn = Attention(d, config.num_heads, bias=not llama)
        self.cross_attn = Attention(d, config.num_heads, bias=not llama)
        self.ffn = FeedForward(d, config.ffn_dim, config.ffn_type, config.dropout)
        self.drop = nn.Dropout(config.dropout)

    def forward(self, x: torch.Tensor, memory_kv: tuple[torch.Tensor, torch.Tensor], memory_mask: torch.Tensor,
                cache: dict | None = None) -> torch.Tensor:
        h = self.norm1(x)
        k, v = self.self_attn.kv(h)
        past = 0
        if cache is not None:
            if "k" in cache:
                past = cache["k"].shape[2]
                k, v = torch.cat([cache["k"], k], 2), torch.cat([cache["v"], v], 2)
            cache["k"], cache["v"] = k, v
        n = x.shape[1]
        if past == 0:
            a = self.self_attn.attend(h, k, v, causal=n > 1)
        elif n == 1:
            a = self.self_attn.attend(h, k, v)  # the new position sees everything before it
        else:
            mask = torch.ones(n, past + n, dtype=torch.bool, device=x.device).tril(past)
            a = self.self_attn.attend(h, k, v, mask=mask)
        x = x + self.drop(a)
        x = x + self.drop(self.cross_attn.attend(self.norm2(x), *memory_kv, mask=memory_mask))
        return x + self.ffn(self.norm3(x))


def _scenes_of(dataset):
    """The scenes behind stage 2's samples (a SceneDataset, or samples with a ``.scene``), one at a time."""
    for i in range(len(dataset)):
        scene = dataset.scene(i, load_image=False) if hasattr(dataset, "scene") else getattr(dataset[i], "scene", None)
        if scene is None:
            raise ValidationError(f"dynvla with dynamics tokens needs scene samples (a SceneDataset): item {i} "
                                  f"has no .scene with agent tracks and the expert future")
        yield scene


class LoRAUpdate(nn.Module):
    """The low-rank update ``scale * B A x`` a decoder-LoRA adds to one frozen LLM linear layer (B starts at 0)."""

    def __init__(self, in_features: int, out_features: int, rank: int, scale: float) -> None:
        super().__init__()
        self.A = nn.Parameter(torch.empty(rank, in_features))
        self.B = nn.Parameter(torch.zeros(out_features, rank))
        nn.init.kaiming_uniform_(self.A, a=5 ** 0.5)  # peft's LoRA init
        self.scale = float(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(F.linear(x.to(self.A.dtype), self.A), self.B) * self.scale


class _LMMemory:
    """What the backbone's LLM continues (``decode_with_backbone``): the prompt's input sequence, its mask and
    each sample's prompt length (the first continuation position: prompts are right-padded)."""

    def __init__(self, inputs: torch.Tensor, mask: torch.Tensor) -> None:
        self.inputs, self.mask = inputs, mask.long()
        self.lengths = self.mask.sum(1)

    def repeat(self, group: int) -> "_LMMemory":
        return _LMMemory(self.inputs.repeat_interleave(group, 0), self.mask.repeat_interleave(group, 0))


class DynVLADecoder(nn.Module):
    """``ActionDecoder`` over FAST tokens. ``feature_dim`` is the backbone's ``hidden_size`` (d_h).

    Besides the contract it offers ``fit_to_targets`` (stage 2 fits the tokenizer on its training split)
    and, for RL, ``rl_sample`` / ``rl_log_prob`` (per-token log-probabilities of sampled action tokens).
    With ``config.decode_with_backbone`` it decodes with the backbone's LLM (:meth:`attach_backbone`, done by
    the planner): psi is then ``embed_rows``, ``head_rows``, the conditioning MLPs and, with
    ``decoder_lora_rank``, ``decoder_lora`` (low-rank updates of the LLM's linear layers, applied by hooks only
    while this decoder runs the LLM).
    """

    def __init__(self, config: DynVLAConfig, feature_dim: int, tokenizer: FASTActionTokenizer | None = None):
        super().__init__()
        self.config = config
        self.num_poses, self.interval_s = config.num_poses, config.interval_s
        self.feature_dim = int(feature_dim)
        v = config.vocab_size  # table size: the fitted BPE vocabulary may be smaller (the rest is never chosen)
        self.pad_id, self.boa_id, self.eoa_id, self.bod_id, self.eod_id = range(v, v + len(SPECIALS))
        self.dyn_base = v + len(SPECIALS)  # ego codes, then environment codes
        q, codes = config.dynamics_queries, config.dynamics_codes
        self.n_dyn = config.dynamics_transitions * 2 * q
        self.total_vocab = self.dyn_base + (2 * codes if self.n_dyn else 0)
        self.max_action_tokens = config.num_coefficients  # worst case: one token per coefficient
        self.prefix_len = 5 if config.cv_prefix else 3
        self.dyn_len = self.n_dyn + 2 if self.n_dyn else 0  # <BOD> codes <EOD>
        self.vlm = bool(config.decode_with_backbone)
        self.__dict__["_backbone"] = None  # decode_with_backbone: the backbone (not a submodule: never trained here)
        d = self.feature_dim if self.vlm else config.d_model
        if not self.vlm:
            self.feature_proj = nn.Sequential(nn.Linear(self.feature_dim, d), nn.LayerNorm(d))
            if config.past_frame:  # which of the two input frames (t - 1 s, t) a backbone token is of
                self.frame_emb = nn.Embedding(2, d)
                nn.init.normal_(self.frame_emb.weight, std=0.1)
        self.history_mlp = _mlp(config.history_len * 3, d)
        self.state_mlp = _mlp(4, d)
        self.command_emb = nn.Embedding(4, d)
        if self.vlm:
            # the new vocabulary rows (input embedding, LM head), N(0, d^-1/2) like the tiny LLMs' own rows
            self.embed_rows = nn.Embedding(self.total_vocab, d)
            self.head_rows = nn.Linear(d, self.total_vocab, bias=False)
            nn.init.normal_(self.embed_rows.weight, std=d ** -0.5)
            nn.init.normal_(self.head_rows.weight, std=d ** -0.5)
            self.decoder_lora = nn.ModuleList()
            if config.decoder_lora_modules:  # a saved decoder-LoRA: its layers are known before the backbone
                self._build_lora(config.decoder_lora_modules)
        else:
            self.token_emb = nn.Embedding(self.total_vocab, d)
            self.pos_emb = nn.Embedding(self.prefix_len + self.dyn_len + 1 + self.max_action_tokens + 1, d)
        self.dynamics_tokenizer = None
        self.last_dynamics: torch.Tensor | None = None  # the dynamics codes of the last decode_tokens call
        if self.n_dyn:
            from .modeling_dynamics import DynamicsTokenizer, DynamicsTokenizerConfig

            self.dynamics_tokenizer = DynamicsTokenizer(DynamicsTokenizerConfig(queries=q, codes=codes))
            self.dynamics_tokenizer.requires_grad_(False)  # fitted on its own (fit_to_dataset), then fixed
        if not self.vlm:
            self.layers = nn.ModuleList(DecoderLayer(config) for _ in range(config.num_layers))
            self.norm = nn.RMSNorm(d, eps=1e-6) if config.ffn_type == "swiglu" else nn.LayerNorm(d)
            # tied input/output embeddings (as in the LMs DynVLA builds on): logits = token_emb(h) + lm_bias. (A
            # bias of its own rather than a shared nn.Linear: safetensors refuses tensors shared between two keys.)
            self.lm_bias = nn.Parameter(torch.zeros(self.total_vocab))
            nn.init.normal_(self.token_emb.weight, std=d ** -0.5)  # unit-scale logits (N(0, 1) rows give ~sqrt(d))
        self.register_buffer("token_len", torch.zeros(self.total_vocab, dtype=torch.long), persistent=False)
        self.register_buffer("is_action", torch.zeros(self.total_vocab, dtype=torch.bool), persistent=False)
        self._set_tokenizer(tokenizer or FASTActionTokenizer(config))

    # ------------------------------------------------------------ VLM decoding
    def attach_backbone(self, backbone) -> None:
        """Decode with ``backbone``'s LLM (``decode_with_backbone``); it must offer
        :class:`geovla_core.LanguageModelBackbone`. The backbone is referenced, not owned: its weights are
        neither in this decoder's parameters nor in its saved state."""
        backbone = require_lm_decoding(backbone, "decode_with_backbone", "dynvla")
        if self.config.past_frame and not callable(getattr(backbone, "encode_frames", None)):
            name = getattr(backbone, "family", None) or type(backbone).__name__
            raise ConfigError(f"dynvla: past_frame with decode_with_backbone needs a backbone encoding both frames "
                              f"in one prompt sequence (geovla_core.MultiFrameBackbone); backbone '{name}' does not "
                              f"(set past_frame: false or decode_with_backbone: false)")
        if self.config.decoder_lora_rank:
            layers = [[n, int(m.in_features), int(m.out_features)]
                      for n, m in ((n, backbone.get_submodule(n)) for n in backbone.lora_targets().llm)]
            if not layers:
                raise ValidationError(f"dynvla decoder_lora_rank: backbone '{getattr(backbone, 'family', '?')}' "
                                      f"names no LLM linear layers (lora_targets().llm)")
            known = self.config.decoder_lora_modules
            if known is None:
                self.config.decoder_lora_modules = layers
                self._build_lora(layers)
            elif [list(m) for m in known] != layers:
                raise ValidationError("dynvla decoder-LoRA: the backbone's LLM layers differ from the ones the "
                                      "decoder's LoRA was built for (config field 'decoder_lora_modules')")
        self.__dict__["_backbone"] = backbone

    def _build_lora(self, layers: list) -> None:
        c = self.config
        self.decoder_lora = nn.ModuleList(
            LoRAUpdate(int(i), int(o), c.decoder_lora_rank, c.decoder_lora_alpha / c.decoder_lora_rank)
            for _, i, o in layers).to(self._device)

    def _lora_hooks(self, backbone) -> list:
        """Forward hooks adding the decoder-LoRA's updates to the LLM's layers (removed after the call)."""
        hooks = []
        for (name, _, _), update in zip(self.config.decoder_lora_modules or [], self.decoder_lora):
            def add(module, args, output, update=update):
                return output + update(args[0]).to(output.dtype)
            hooks.append(backbone.get_submodule(name).register_forward_hook(add))
        return hooks

    @property
    def backbone_lm(self):
        if self._backbone is None:
            raise ValidationError("dynvla decode_with_backbone: no backbone attached; build the decoder through "
                                  "DynVLAPlanner (or call decoder.attach_backbone(backbone))")
        return self._backbone

    @property
    def needs_lm_inputs(self) -> bool:
        """Whether the decoder reads ``BackboneOutput.lm_inputs`` (stage 2 then encodes instead of caching F)."""
        return self.vlm

    @property
    def vocab_offset(self) -> int:
        """Id of this decoder's token 0 in the backbone's (extended) vocabulary: ``lm_vocab_size``."""
        return int(self.backbone_lm.lm_vocab_size) if self.vlm else 0

    def vocabulary_ids(self, tokens: torch.Tensor) -> torch.Tensor:
        """This decoder's token ids -> ids in the vocabulary the decoding model reads (the backbone's,
        extended by these rows, with ``decode_with_backbone``; its own otherwise)."""
        return tokens + self.vocab_offset

    @property
    def _device(self) -> torch.device:
        return self.command_emb.weight.device

    def _embed(self, ids: torch.Tensor) -> torch.Tensor:
        return self.embed_rows(ids) if self.vlm else self.token_emb(ids)

    def _lm_logits(self, x: torch.Tensor, start: int, memory: _LMMemory, cache: dict | None,
                   full_vocab: bool) -> torch.Tensor:
        """The backbone's LLM continuing the prompt with embeddings ``x`` at continuation offsets ``start ..``;
        logits of the new rows (``full_vocab``: the backbone's rows first, then the new ones)."""
        lm = self.backbone_lm
        b, n = x.shape[:2]
        past = None if cache is None else cache.get("past")
        if start == 0 and past is not None:
            raise ValidationError("dynvla: a key/value cache must start empty")
        ones = torch.ones(b, start + n, dtype=memory.mask.dtype, device=x.device)
        mask = torch.cat([memory.mask, ones], 1)
        pos = memory.lengths[:, None] + torch.arange(start, start + n, device=x.device)
        if start == 0:  # the prompt itself: its positions 0..K-1 (padding masked)
            k = memory.inputs.shape[1]
            x = torch.cat([memory.inputs.to(x.dtype), x], 1)
            pos = torch.cat([torch.arange(k, device=x.device).expand(b, -1), pos], 1)
        elif past is None:
            raise ValidationError("dynvla: continuing at an offset needs the key/value cache of what came before")
        hooks = self._lora_hooks(lm) if len(self.decoder_lora) else []
        try:
            hidden, past = lm.lm_forward(x, mask, pos, past_key_values=past, use_cache=cache is not None)
        finally:
            for h in hooks:
                h.remove()
        if cache is not None:
            cache["past"] = past
        hidden = hidden[:, -n:].to(self.head_rows.weight.dtype)
        own = self.head_rows(hidden)
        if not full_vocab:
            return own
        base = lm.lm_output_embeddings()(hidden.to(lm.lm_output_embeddings().weight.dtype))
        return torch.cat([base.to(own.dtype), own], -1)

    def _new_cache(self):
        return {} if self.vlm else [{} for _ in self.layers]

    def _forward(self, x: torch.Tensor, start: int, memory, cache=None, full_vocab: bool = False) -> torch.Tensor:
        """Logits ``(B, L, V)`` of embedded inputs ``x`` at sequence offsets ``start ..`` (after the prompt with
        ``decode_with_backbone``), extending ``cache`` when given."""
        if self.vlm:
            return self._lm_logits(x, start, memory, cache, full_vocab)
        kv, mask = memory
        return self._run(x, start, kv, mask, cache)

    def _set_tokenizer(self, tokenizer: FASTActionTokenizer) -> None:
        self.tokenizer = tokenizer
        lengths = torch.from_numpy(tokenizer.token_lengths())
        self.token_len.zero_()
        self.token_len[: len(lengths)] = lengths.to(self.token_len.device)
        self.is_action.zero_()
        self.is_action[: len(lengths)] = True

    def fit_to_targets(self, targets: torch.Tensor) -> bool:
        """Fit the FAST statistics and merges on stage 2's training targets ``(N, n, 3)``, once.

        Done only for a decoder whose tokenizer has not yet seen data (``config.action_quantiles`` unset) and
        with ``fit_on_train``; returns whether it refitted. A loaded or resumed planner keeps its tokenizer.
        """
        if not self.config.fit_on_train or self.config.action_quantiles is not None:
            return False
        from .processing_dynvla import fit_quantiles

        poses = targets.detach().double().cpu().numpy()
        tok = FASTActionTokenizer.fit(self.config, poses)
        self.config.action_quantiles = tok.quantiles if tok.quantiles is not None else fit_quantiles(poses)
        self._set_tokenizer(tok)
        return True

    def fit_to_dataset(self, dataset) -> dict[str, torch.Tensor] | None:
        """Stage 2's per-sample extra targets: with dynamics tokens, fit the dynamics tokenizer on the training
        scenes' frames (once) and return ``{"dynamics": (N, n_dyn) code ids}``; ``None`` without them."""
        if not self.n_dyn:
            return None
        from .modeling_dynamics import fit_dynamics_tokenizer
        from .processing_dynamics import dynamics_targets

        tok, device = self.dynamics_tokenizer, self._device
        data = dynamics_targets(_scenes_of(dataset), tuple(float(s) for s in range(self.config.dynamics_transitions + 1)),
                                tok.config.image_size, tok.config.bev_size)
        data = {k: torch.from_numpy(v).to(device) for k, v in data.items()}
        if not self.config.dynamics_fitted:
            tok.requires_grad_(True)
            with torch.enable_grad():
                fit_dynamics_tokenizer(tok, data["images"], data["bev"], data["actions"],
                                       steps=self.config.dynamics_fit_steps, seed=self.config.seed)
            self.config.dynamics_fitted = True
        tok.requires_grad_(False).eval()  # fixed from here on (stage 2 set every decoder parameter trainable)
        return {"dynamics": self.dynamics_ids(tok.encode(data["images"]))}

    def dynamics_ids(self, codes: torch.Tensor) -> torch.Tensor:
        """Tokenizer code ids ``(B, n_dyn)`` (per transition: q ego, then q env) -> vocabulary ids."""
        q, c = self.config.dynamics_queries, self.config.dynamics_codes
        is_env = (torch.arange(codes.shape[1], device=codes.device) % (2 * q)) >= q
        return self.dyn_base + codes + c * is_env.long()

    def _dyn_allowed(self, j: int) -> torch.Tensor:
        """``(V,)`` the ids allowed at dynamics position ``j``: its codebook's range."""
        q, c = self.config.dynamics_queries, self.config.dynamics_codes
        lo = self.dyn_base + (c if j % (2 * q) >= q else 0)
        allowed = torch.zeros(self.total_vocab, dtype=torch.bool, device=self._device)
        allowed[lo:lo + c] = True
        return allowed

    # ------------------------------------------------------------------ pieces
    def _check(self, features: BackboneOutput, history: torch.Tensor) -> None:
        if features.hidden_states.shape[-1] != self.feature_dim:
            raise ValidationError(
                f"dynvla decoder was built for backbone hidden size {self.feature_dim}, "
                f"got hidden states of size {features.hidden_states.shape[-1]}"
            )
        if history.shape[1:] != (self.config.history_len, 3):
            raise ValidationError(f"dynvla decoder expects history (B, {self.config.history_len}, 3), got {tuple(history.shape)}")

    def _prefix(self, history: torch.Tensor, ego_state: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        c = self.config
        h = self.history_mlp(history.flatten(1).float() / c.history_scale)
        s = self.state_mlp(ego_state.float() / c.state_scale)
        parts = [torch.stack([h, s, self.command_emb(command.long())], 1)]
        if c.cv_prefix:
            parts.append(self._embed(self.constant_velocity_symbols(ego_state)))  # (B, 2, d)
        return torch.cat(parts, 1)

    def constant_velocity_symbols(self, ego_state: torch.Tensor) -> torch.Tensor:
        """``(B, 2)`` token ids of the quantised DC coefficients (x, y) of keeping the current velocity."""
        t = self.config.interval_s * np.arange(1, self.num_poses + 1)
        vel = ego_state[:, :2].detach().double().cpu().numpy()
        poses = np.zeros((vel.shape[0], self.num_poses, 3))
        poses[:, :, :2] = vel[:, None, :] * t[None, :, None]
        q = self.tokenizer.to_coefficients(poses)[:, :2]
        ids = [[self.tokenizer.symbol_id(int(v)) for v in row] for row in q]
        return torch.tensor(ids, dtype=torch.long, device=ego_state.device)

    def _memory(self, features: BackboneOutput):
        if self.vlm:
            if features.lm_inputs is None:
                raise ValidationError("dynvla decode_with_backbone needs the prompt's LLM input sequence "
                                      "(BackboneOutput.lm_inputs) from the backbone's encode(); cached stage-2 "
                                      "features do not hold it")
            return _LMMemory(features.lm_inputs.to(self.embed_rows.weight.dtype), features.attention_mask)
        memory = self.feature_proj(features.hidden_states.to(self.token_emb.weight.dtype))
        if self.config.past_frame:
            if features.frame_ids is None or features.frame_ids.shape != features.attention_mask.shape:
                raise ValidationError("dynvla past_frame: the backbone features carry no frame_ids; encode both "
                                      "input frames (t - 1 s, t) with geovla_core.encode_inputs / the planner's "
                                      "input_frames")
            memory = memory + self.frame_emb(features.frame_ids.clamp(0, 1))
        mask = features.attention_mask.bool()[:, None, None, :]  # True where attended
        return [layer.cross_attn.kv(memory) for layer in self.layers], mask

    @staticmethod
    def _repeat(memory, prefix: torch.Tensor, group: int) -> tuple:
        """``(memory, prefix)`` with each sample repeated ``group`` times (rows of a sample adjacent)."""
        if group == 1:
            return memory, prefix
        if isinstance(memory, _LMMemory):
            return memory.repeat(group), prefix.repeat_interleave(group, 0)
        kv, mask = memory
        kv = [tuple(t.repeat_interleave(group, 0) for t in p) for p in kv]
        return (kv, mask.repeat_interleave(group, 0)), prefix.repeat_interleave(group, 0)

    def _run(self, x: torch.Tensor, start: int, kv: list, mask: torch.Tensor, caches: list | None = None) -> torch.Tensor:
        """Logits ``(B, L, V)`` of embedded inputs ``x`` at positions ``start ..``."""
        x = x + self.pos_emb(torch.arange(start, start + x.shape[1], device=x.device))
        for i, layer in enumerate(self.layers):
            x = layer(x, kv[i], mask, None if caches is None else caches[i])
        return F.linear(self.norm(x), self.token_emb.weight, self.lm_bias)

    def target_tokens(self, target: torch.Tensor) -> torch.Tensor:
        """Expert trajectories -> ``(B, L + 1)`` token ids ending in ``<EOA>``, padded with ``<PAD>``."""
        ids = self.tokenizer.encode(target.detach().double().cpu().numpy())
        width = max(len(s) for s in ids) + 1
        out = torch.full((len(ids), width), self.pad_id, dtype=torch.long)
        for i, s in enumerate(ids):
            out[i, : len(s)] = torch.tensor(s, dtype=torch.long)
            out[i, len(s)] = self.eoa_id
        return out.to(target.device)

    def _allowed(self, remaining: torch.Tensor) -> torch.Tensor:
        """``(..., V)`` tokens allowed with ``remaining`` coefficients free: fitting action tokens and ``<EOA>``."""
        allowed = self.is_action & (self.token_len <= remaining[..., None])
        allowed[..., self.eoa_id] = True
        return allowed

    # --------------------------------------------------------------- the contract
    def loss(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
             command: torch.Tensor, target: torch.Tensor, dynamics: torch.Tensor | None = None) -> torch.Tensor:
        """Next-token cross-entropy over the action tokens and ``<EOA>`` (mean over real tokens); with dynamics
        tokens, ``CE(dynamics codes, <EOD>, <BOA>) + action_loss_weight * CE(actions, <EOA>)``."""
        self._check(features, history)
        labels = self.target_tokens(target)
        memory = self._memory(features)
        prefix = self._prefix(history, ego_state, command)
        off = self.vocab_offset  # with decode_with_backbone: CE over the backbone's vocabulary and the new rows

        def teacher_forced(inputs: torch.Tensor, targets: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
            logits = self._forward(torch.cat([prefix, self._embed(inputs)], 1), 0, memory, full_vocab=True)
            return F.cross_entropy(logits[:, self.prefix_len:].transpose(1, 2), targets + off,
                                   ignore_index=self.pad_id + off, reduction=reduction)

        if not self.n_dyn:
            boa = torch.full_like(labels[:, :1], self.boa_id)
            return teacher_forced(torch.cat([boa, labels[:, :-1]], 1), labels)  # inputs under padding are ignored
        if dynamics is None or dynamics.shape != (labels.shape[0], self.n_dyn):
            raise ValidationError(f"dynvla with dynamics tokens: loss needs dynamics targets (B, {self.n_dyn}) "
                                  f"(stage 2 gets them from fit_to_dataset), got "
                                  f"{None if dynamics is None else tuple(dynamics.shape)}")
        seq = cot_sequence(labels, dynamics, bod=self.bod_id, eod=self.eod_id, boa=self.boa_id)
        inputs, full = seq[:, :-1], seq[:, 1:]
        ce = teacher_forced(inputs, full, reduction="none")
        k = self.n_dyn + 2
        real = full[:, k:].ne(self.pad_id).float()
        action = (ce[:, k:] * real).sum() / real.sum().clamp_min(1.0)
        return ce[:, :k].mean() + float(self.config.action_loss_weight) * action

    @torch.no_grad()
    def decode_tokens(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                      command: torch.Tensor, group: int = 1, sample: bool = False,
                      use_cache: bool = True) -> torch.Tensor:
        """``(B group, L)`` chosen ids: action tokens, then ``<EOA>``, then ``<PAD>`` (greedy, or sampled at
        temperature 1 from the constrained distribution with torch's global RNG)."""
        self._check(features, history)
        memory, prefix = self._repeat(self._memory(features), self._prefix(history, ego_state, command), group)
        b, device = prefix.shape[0], prefix.device
        remaining = torch.full((b,), self.config.num_coefficients, dtype=torch.long, device=device)
        done = torch.zeros(b, dtype=torch.bool, device=device)
        cache = self._new_cache() if use_cache else None
        inputs = torch.full((b, 1), self.bod_id if self.n_dyn else self.boa_id, dtype=torch.long, device=device)

        def feed(new: torch.Tensor) -> torch.Tensor:  # append ids (B, k); logits (B, V) after the last one
            nonlocal inputs
            inputs = torch.cat([inputs, new], 1)
            if use_cache:
                out = self._forward(self._embed(new), self.prefix_len + inputs.shape[1] - new.shape[1], memory, cache)
            else:
                out = self._forward(torch.cat([prefix, self._embed(inputs)], 1), 0, memory)
            return out[:, -1].float()

        logits = self._forward(torch.cat([prefix, self._embed(inputs)], 1), 0, memory, cache)[:, -1].float()
        dyn: list[torch.Tensor] = []
        for j in range(self.n_dyn):  # dynamics codes, each from its own codebook's range
            lj = logits.masked_fill(~self._dyn_allowed(j), float("-inf"))
            nxt = torch.multinomial(torch.softmax(lj, -1), 1)[:, 0] if sample else lj.argmax(-1)
            dyn.append(nxt)
            logits = feed(nxt[:, None])
        if self.n_dyn:
            logits = feed(torch.tensor([self.eod_id, self.boa_id], device=device).expand(b, -1))
        self.last_dynamics = torch.stack(dyn, 1) if dyn else None
        chosen: list[torch.Tensor] = []
        for _ in range(self.max_action_tokens + 1):
            logits = logits.masked_fill(~self._allowed(remaining), float("-inf"))
            if sample:
                nxt = torch.multinomial(torch.softmax(logits, -1), 1)[:, 0]
            else:
                nxt = logits.argmax(-1)
            nxt = torch.where(done, torch.full_like(nxt, self.pad_id), nxt)
            remaining = remaining - torch.where(done, torch.zeros_like(nxt), self.token_len[nxt])
            done = done | nxt.eq(self.eoa_id)
            chosen.append(nxt)
            if bool(done.all()):
                break
            logits = feed(nxt[:, None])
        return torch.stack(chosen, 1)

    def _to_poses(self, tokens: torch.Tensor, device: torch.device) -> torch.Tensor:
        seqs = [[t for t in row if t < self.pad_id] for row in tokens.cpu().tolist()]
        return torch.from_numpy(self.tokenizer.decode(seqs)).to(device=device, dtype=torch.float32)

    def generate(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                 command: torch.Tensor, use_cache: bool = True) -> list[list[int]]:
        """Greedy decoding: the action token ids of each sample, up to its ``<EOA>``."""
        tokens = self.decode_tokens(features, history, ego_state, command, use_cache=use_cache)
        return [[t for t in row if t < self.pad_id] for row in tokens.cpu().tolist()]

    def predict(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                command: torch.Tensor) -> torch.Tensor:
        """``(B, num_poses, 3)`` poses from the decoded tokens (always finite, always the right length)."""
        return self._to_poses(self.decode_tokens(features, history, ego_state, command), history.device)

    # --------------------------------------------------------------- RL (GRPO)
    @torch.no_grad()
    def rl_sample(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                  command: torch.Tensor, group: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``group`` sampled token sequences per sample (rows of a sample adjacent): ``(poses, tokens)``."""
        tokens = self.decode_tokens(features, history, ego_state, command, group=group, sample=True)
        poses = self._to_poses(tokens, history.device)
        if self.n_dyn:  # the sampled dynamics codes travel with the actions: they condition the action tokens
            tokens = torch.cat([self.last_dynamics, tokens], 1)
        return poses, tokens

    def rl_log_prob(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                    command: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """``(N, L)`` log-probabilities of ``tokens`` (``N`` a multiple of B) under the constrained sampling
        distribution; 0 at ``<PAD>`` positions."""
        group = tokens.shape[0] // history.shape[0]
        memory, prefix = self._repeat(self._memory(features), self._prefix(history, ego_state, command), group)
        lead = torch.full_like(tokens[:, :1], self.boa_id)
        if self.n_dyn:  # <BOD> codes <EOD> <BOA> as context; log-probabilities of the action tokens only
            dyn, tokens = tokens[:, : self.n_dyn], tokens[:, self.n_dyn:]
            b = tokens.shape[0]
            lead = torch.cat([torch.full((b, 1), self.bod_id, device=tokens.device), dyn,
                              torch.tensor([self.eod_id, self.boa_id], device=tokens.device).expand(b, -1)], 1)
        inputs = torch.cat([lead, tokens[:, :-1]], 1)
        inputs = inputs.masked_fill(inputs.eq(self.pad_id), self.eoa_id)  # never read: positions after <EOA>
        logits = self._forward(torch.cat([prefix, self._embed(inputs)], 1), 0, memory)
        logits = logits[:, self.prefix_len + lead.shape[1] - 1:].float()
        real = ~tokens.eq(self.pad_id)
        used = torch.cumsum(torch.where(real, self.token_len[tokens], 0), 1)
        remaining = self.config.num_coefficients - (used - torch.where(real, self.token_len[tokens], 0))
        logits = logits.masked_fill(~self._allowed(remaining), float("-inf"))
        safe = torch.where(real, tokens, torch.full_like(tokens, self.eoa_id))
        logp = torch.log_softmax(logits, -1).gather(-1, safe[..., None])[..., 0]
        return torch.where(real, logp, torch.zeros_like(logp))
