"""The Hugging Face VLA adapter end to end on a tiny randomly initialised LLaVA built from configs here
(no download, no network): vocabulary, constrained decoding, LoRA, reference log-probs, DPO."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers", reason="the hf extra (transformers, peft) is not installed")
pytest.importorskip("peft", reason="the hf extra (transformers, peft) is not installed")

from transformers import CLIPVisionConfig, LlamaConfig, LlavaConfig, LlavaForConditionalGeneration  # noqa: E402

from vdrive_eval.model.hf_adapter import HFVLA, action_tokens, layout_token_names  # noqa: E402
from vdrive_eval.model.vla import VLA, TokenLayout, VLABatch  # noqa: E402



pytestmark = pytest.mark.usefixtures("one_thread")  # tests/model/conftest.py


BASE_VOCAB = 50
IMAGE_TOKEN = 49
LAYOUT = TokenLayout(n_codes=3, codebook_size=5, horizon=2, action_bins=5, waypoint_bins=7,
                     x_range_m=(-2.0, 10.0), y_range_m=(-4.0, 4.0))


def tiny_llava(seed=0):
    torch.manual_seed(seed)
    text = LlamaConfig(vocab_size=BASE_VOCAB, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                       num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=256,
                       tie_word_embeddings=True, initializer_range=0.3)
    vision = CLIPVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=4,
                              image_size=16, patch_size=8, num_channels=3, projection_dim=32, initializer_range=0.3)
    cfg = LlavaConfig(vision_config=vision, text_config=text, image_token_id=IMAGE_TOKEN,
                      vision_feature_select_strategy="default", vision_feature_layer=-1, tie_word_embeddings=True)
    return LlavaForConditionalGeneration(cfg).eval()


def make(frames=1, seed=0, **kw):
    return HFVLA(tiny_llava(seed), LAYOUT, frames=frames, lora={"r": 4, "lora_alpha": 8}, **kw)


def batch(b=3, frames=1, seed=1):
    g = torch.Generator().manual_seed(seed)
    image = torch.rand(b, 3 * frames, 24, 48, generator=g)
    prev_action = torch.tensor([[0.2, 0.5, 0.0], [-0.9, 0.1, 0.3], [0.0, 1.0, 1.0]])[:b]
    prev_command = torch.eye(3)[torch.tensor([0, 1, 2])[:b]]
    return image, prev_action, prev_command


def targets(b=3, seed=2):
    g = torch.Generator().manual_seed(seed)
    codes = torch.randint(0, LAYOUT.codebook_size, (b, LAYOUT.n_codes), generator=g)
    action = torch.rand(b, 3, generator=g) * torch.tensor([2.0, 1.0, 1.0]) - torch.tensor([1.0, 0.0, 0.0])
    command = torch.randint(0, 3, (b,), generator=g)
    traj = torch.stack([torch.rand(b, 2, generator=g) * 8, torch.rand(b, 2, generator=g) * 4 - 2], -1)
    return LAYOUT.encode(codes, action, command, traj)


def test_token_names_cover_the_layout_once():
    names = layout_token_names(LAYOUT)
    assert len(names) == len(set(names)) == LAYOUT.vocab_size == 5 + 3 * 5 + 3 + 2 * 7
    assert names[0] == "<vd_code_0>" and names[5] == "<vd_steer_0>" and names[20] == "<vd_cmd_left>"


def test_action_tokens_match_the_layouts_bins():
    a = torch.tensor([[-1.0, 0.0, 1.0], [0.26, 0.49, 0.6]])
    ids = action_tokens(LAYOUT, a, torch.tensor([2, 0]))
    # steer [-1, 1] in 5 bins: -1 -> 0, 0.26 -> round(2.52) = 3; throttle [0, 1]: 0 -> 0, 0.49 -> round(1.96) = 2
    assert ids.tolist() == [[5 + 0, 10 + 0, 15 + 4, 20 + 2], [5 + 3, 10 + 2, 15 + 2, 20 + 0]]


def test_vocabulary_grows_by_the_layout_and_two_markers():
    vla = make()
    assert vla.layout_ids.tolist() == list(range(BASE_VOCAB, BASE_VOCAB + LAYOUT.vocab_size))
    assert (vla.prev_id, vla.out_id) == (BASE_VOCAB + LAYOUT.vocab_size, BASE_VOCAB + LAYOUT.vocab_size + 1)
    out = vla.model(input_ids=vla.prompt(*batch()[1:]), pixel_values=vla.pixel_values(batch()[0]))
    assert out.logits.shape[-1] == BASE_VOCAB + LAYOUT.vocab_size + 2
    assert isinstance(vla, VLA)


def test_prompt_layout():
    vla = make(frames=2)
    _, a, c = batch(frames=2)
    p = vla.prompt(a, c)
    assert vla.image_tokens == 4  # (16 / 8)^2 patches, the CLS feature dropped ("default")
    assert p.shape == (3, 2 * 4 + 1 + 4 + 1)
    assert (p[:, :8] == IMAGE_TOKEN).all() and (p[:, 8] == vla.prev_id).all() and (p[:, -1] == vla.out_id).all()
    assert p[0, 9:13].tolist() == vla.layout_ids[action_tokens(LAYOUT, a, c)][0].tolist()


def test_only_lora_new_tokens_and_projector_train():
    vla = make()
    names = [n for n, p in vla.model.named_parameters() if p.requires_grad]
    assert names and all(("lora_" in n) or ("trainable_tokens" in n) or ("multi_modal_projector" in n) for n in names)
    assert any("trainable_tokens" in n for n in names) and any("lora_A" in n for n in names)
    frozen = [n for n, p in vla.model.named_parameters() if not p.requires_grad]
    assert any("vision_tower" in n for n in frozen) and any("mlp" in n for n in frozen)


def test_decoding_is_constrained_per_slot_and_agrees_with_teacher_forcing():
    vla = make()
    image, a, c = batch()
    tokens, step_logits = vla.decode_tokens(image, a, c)
    for slot, (start, size) in enumerate(LAYOUT.slots()):
        assert ((tokens[:, slot] >= start) & (tokens[:, slot] < start + size)).all()
        assert torch.isinf(step_logits[:, slot, :start]).all() and torch.isinf(step_logits[:, slot, start + size:]).all()
    # the cached step-by-step logits equal one teacher-forced pass over the decoded tokens
    forced = vla.slot_logits(image, a, c, tokens)
    finite = torch.isfinite(forced)
    assert torch.equal(finite, torch.isfinite(step_logits))
    assert torch.allclose(forced[finite], step_logits[finite], atol=1e-4)
    out = vla.predict(image, a, c)
    assert out.codes.shape == (3, LAYOUT.n_codes) and out.trajectory.shape == (3, LAYOUT.horizon, 2)
    assert torch.equal(out.codes, tokens[:, :LAYOUT.n_codes])
    assert torch.equal(out.command, tokens[:, LAYOUT.n_codes + 3] - LAYOUT.slots()[LAYOUT.n_codes + 3][0])
    lo, hi = LAYOUT.value_ranges()[0]
    assert ((out.action[:, 0] >= lo) & (out.action[:, 0] <= hi)).all()


def test_log_probs_are_normalised_over_each_slot():
    vla = make()
    image, a, c = batch()
    tokens = targets()
    logits = vla.slot_logits(image, a, c, tokens)
    for slot, (start, size) in enumerate(LAYOUT.slots()):
        total = logits[:, slot, start:start + size].logsumexp(-1) - logits[:, slot].logsumexp(-1)
        assert torch.allclose(total, torch.zeros(3), atol=1e-6)
    lp = vla.token_log_probs(image, a, c, tokens)
    assert (lp < 0).all()
    assert torch.allclose(vla.log_likelihood(VLABatch(image, a, c), tokens), lp.sum(-1))
    # the random model is not uniform over a slot (its logits differ), so the tests below can see changes
    assert lp.std() > 0.05


def test_pretraining_then_dpo_with_the_adapter_disabled_as_reference():
    vla = make()
    image, a, c = batch()
    chosen, rejected = targets(seed=2), targets(seed=3)
    before = vla.log_likelihood(VLABatch(image, a, c), chosen).detach()
    assert torch.allclose(vla.reference_log_likelihood(VLABatch(image, a, c), chosen), before)  # LoRA B starts at 0
    opt = torch.optim.Adam(vla.trainable_parameters(), lr=2e-2)
    for _ in range(30):
        loss = vla.token_loss(VLABatch(image, a, c), chosen, sigma_bins=0.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    sft = vla.log_likelihood(VLABatch(image, a, c), chosen).detach()
    assert (sft > before + 1.0).all()  # pre-training raised the chosen output's likelihood
    # before the merge the reference is the untrained base ...
    assert torch.allclose(vla.reference_log_likelihood(VLABatch(image, a, c), chosen), before, atol=1e-4)
    n_params = sum(p.numel() for p in vla.model.parameters())
    vla.start_preference_stage()
    # ... after it, the pre-trained VLA, with no second copy of the weights
    assert sum(p.numel() for p in vla.model.parameters()) <= n_params
    ref_c = vla.reference_log_likelihood(VLABatch(image, a, c), chosen)
    assert torch.allclose(ref_c, sft, atol=1e-3)
    assert torch.allclose(vla.log_likelihood(VLABatch(image, a, c), chosen), sft, atol=1e-3)
    ref_r = vla.reference_log_likelihood(VLABatch(image, a, c), rejected)
    opt = torch.optim.Adam(vla.trainable_parameters(), lr=2e-2)
    first = None
    for _ in range(20):
        out = vla.preference_loss(VLABatch(image, a, c), chosen, rejected, beta=0.5)
        first = out.loss.item() if first is None else first
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    assert abs(first - torch.log(torch.tensor(2.0)).item()) < 1e-3  # policy == reference at the start
    final = vla.preference_loss(VLABatch(image, a, c), chosen, rejected, beta=0.5)
    assert final.loss.item() < first - 0.1 and final.accuracy == 1.0
    # the reference did not move while the adapter trained
    assert torch.allclose(vla.reference_log_likelihood(VLABatch(image, a, c), chosen), ref_c, atol=1e-5)
    assert torch.allclose(vla.reference_log_likelihood(VLABatch(image, a, c), rejected), ref_r, atol=1e-5)


def test_the_images_reach_the_output_and_frames_are_separate_images():
    vla = make(frames=2)
    image, a, c = batch(frames=2)
    tokens = targets()
    base = vla.token_log_probs(image, a, c, tokens)
    swapped = torch.cat([image[:, 3:], image[:, :3]], dim=1)  # same frames, other order
    assert not torch.allclose(base, vla.token_log_probs(swapped, a, c, tokens))
    with pytest.raises(ValueError, match="multiple of frames=2"):
        vla.token_log_probs(image[:, :5], a, c, tokens)
    with pytest.raises(ValueError, match="ego-status"):
        vla.predict(image, a, c, ego_status=torch.zeros(3, 3))


def test_a_tokenizer_receives_the_new_tokens():
    tokenizers = pytest.importorskip("tokenizers")
    from transformers import PreTrainedTokenizerFast

    vocab = {f"w{i}": i for i in range(BASE_VOCAB)}
    vocab["<image>"] = IMAGE_TOKEN
    del vocab[f"w{IMAGE_TOKEN}"]
    tok = PreTrainedTokenizerFast(tokenizer_object=tokenizers.Tokenizer(
        tokenizers.models.WordLevel(vocab, unk_token="w0")), unk_token="w0")
    vla = make(tokenizer=tok)
    assert len(tok) == BASE_VOCAB + LAYOUT.vocab_size + 2
    assert tok.convert_tokens_to_ids("<vd_code_0>") == vla.layout_ids[0].item()
    assert tok.convert_tokens_to_ids("<vd_wy_6>") == vla.layout_ids[-1].item()
    assert tok.convert_ids_to_tokens(vla.out_id) == "<vd_out>"
    tokens, _ = vla.decode_tokens(*batch())
    assert tokens.shape == (3, LAYOUT.length)


def test_plugs_into_a_runs_token_layout_and_stacked_frames():
    """The layout of a `tiny` run with 2 frames, the pipeline's frame stacking, a DPO step and decoding."""
    from vdrive_eval.model import pipeline
    from vdrive_eval.model.data import random_model_data
    from vdrive_eval.model.models import code_grid, frame_index, stack_frames, token_layout

    cfg = pipeline.load_config("tiny", {"data": {"history_frames": 2}})
    data = random_model_data(6, image_hw=(32, 64))
    grid = code_grid(cfg, data.image_shape)
    layout = token_layout(cfg, grid[0] * grid[1], cfg["tokenizer"]["model"]["codebook_size"], data.horizon)
    assert layout.length == 8 + 4 + 12
    vla = HFVLA(tiny_llava(), layout, frames=2, lora={"r": 4, "lora_alpha": 8})
    image = stack_frames(torch.as_tensor(data.image), torch.as_tensor(frame_index(data, cfg)))
    assert image.shape == (6, 6, 32, 64)
    a, c = torch.as_tensor(data.prev_action), torch.as_tensor(data.prev_command)
    codes = torch.zeros(6, layout.n_codes, dtype=torch.long)
    chosen = layout.encode(codes, torch.as_tensor(data.action), torch.as_tensor(data.command),
                           torch.as_tensor(data.trajectory))
    rejected = layout.encode(codes, torch.as_tensor(data.risky_action), torch.as_tensor(data.command),
                             torch.as_tensor(data.risky_trajectory))
    out = vla.preference_loss(VLABatch(image, a, c), chosen, rejected)
    assert abs(out.loss.item() - torch.log(torch.tensor(2.0)).item()) < 1e-4
    out.loss.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in vla.trainable_parameters())
    pred = vla.predict(image, a, c)
    assert pred.trajectory.shape == (6, 6, 2) and pred.codes.shape == (6, 8)
