"""Tests of cogrnav.models: COGR / GAL (Eqs. 2-5), TVD (Eq. 6), fusions, the agent variants."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from cogrnav.models import (
    COGR,
    GAL,
    VARIANTS,
    MaskedMultiheadAttention,
    ModelConfig,
    TransformerVisualDecoder,
    build_agent,
    masked_softmax,
    project_to_hyperplane,
    reset_hidden,
    sinusoidal_2d,
)
from cogrnav.perception.node_features import node_feature_dim

T, C, G = 22, 22, 50  # AI2-Thor family: targets == categories; bundled 50-d GloVe
D = node_feature_dim(G)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def random_obs(b: int, c: int = C, p_valid: float = 0.5, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    mask = (torch.rand(b, c, generator=gen) < p_valid).float()
    mask[:, :2] = 1.0  # at least two detections everywhere, so attention has something to mix
    target = torch.randint(0, T, (b,), generator=gen)
    return {
        "visual": torch.rand(b, 512, 7, 7, generator=gen),
        "det_features": torch.randn(b, c, 256, generator=gen) * mask[..., None],
        "det_boxes": torch.rand(b, c, 4, generator=gen) * mask[..., None],
        "det_scores": torch.rand(b, c, generator=gen) * mask,
        "det_mask": mask,
        "target": target,
        "target_category": target.clone(),  # AI2-Thor: target i is category i
        "prev_action": torch.randint(0, 7, (b,), generator=gen),
    }


def make_agent(variant: str, prior: torch.Tensor | None = None, **overrides: object):
    cfg = ModelConfig.preset(variant, glove_dim=G, **overrides)
    if prior is None:
        prior = torch.rand(T, C) * 2 - 1
    gen = torch.Generator().manual_seed(1)
    glove = torch.randn(C, G, generator=gen)
    return build_agent(cfg, prior, glove, torch.arange(T))


def random_nodes(b: int, n: int, p_valid: float = 0.6) -> tuple[torch.Tensor, torch.Tensor]:
    mask = torch.rand(b, n) < p_valid
    mask[:, 0] = True
    nodes = torch.randn(b, n, D) * mask[..., None]
    return nodes, mask


# -- Eqs. (2)-(3): hyperplane projection ------------------------------------------------------


def test_projection_is_orthogonal_to_normal() -> None:
    cogr = COGR(D, C)
    nodes, _ = random_nodes(8, C, p_valid=1.0)
    m_p = torch.rand(8, C) * 2 - 1
    w = cogr.normal(m_p)
    torch.testing.assert_close(w.norm(dim=-1), torch.ones(8))
    proj = cogr.relation_features(nodes, m_p)
    dots = torch.einsum("bnd,bd->bn", proj, w)
    assert dots.abs().max() < 1e-4 * nodes.norm(dim=-1).max()
    # A projection: applying it twice changes nothing, and it removes only the w component.
    torch.testing.assert_close(project_to_hyperplane(proj, w), proj, atol=1e-4, rtol=1e-4)
    along = torch.einsum("bnd,bd->bn", nodes, w)
    torch.testing.assert_close(nodes - proj, along[..., None] * w[:, None, :], atol=1e-4, rtol=1e-4)


# -- Eq. (4): attention adjacency and masking ---------------------------------------------------


@pytest.mark.parametrize("cls", ["gal", "cogr", "gal_verbatim", "cogr_verbatim"])
def test_attention_rows_sum_to_one_and_masked_nodes_get_nothing(cls: str) -> None:
    qk = not cls.endswith("verbatim")
    graph = COGR(D, C, learned_qk=qk) if cls.startswith("cogr") else GAL(D, learned_qk=qk)
    nodes, mask = random_nodes(16, C)
    # Garbage in empty slots must not matter (they neither give nor receive attention).
    noisy = nodes + torch.randn_like(nodes) * (~mask)[..., None]
    m_p = torch.rand(16, C)
    out, adj = graph(noisy, mask, m_p)
    assert adj.shape == (16, C, C)
    assert (adj >= 0).all()
    row_sums = adj.sum(-1)
    torch.testing.assert_close(row_sums[mask], torch.ones(int(mask.sum())))
    assert adj[~mask].abs().sum() == 0  # empty nodes receive nothing
    assert adj.transpose(1, 2)[~mask].abs().sum() == 0  # and give nothing
    assert out[~mask].abs().sum() == 0
    clean_out, _ = graph(nodes, mask, m_p)
    torch.testing.assert_close(out[mask], clean_out[mask])


def test_default_attention_passes_messages() -> None:
    # Why learned_qk is the default: on unit-variance DETR-like features, Eq. (4) verbatim puts
    # almost all weight on the self-loop (no message passing); learned Q/K maps do not.
    nodes, mask = random_nodes(32, C, p_valid=1.0)
    self_weight = {}
    for qk in (True, False):
        _, adj = GAL(D, learned_qk=qk)(nodes, mask)
        self_weight[qk] = torch.diagonal(adj, dim1=1, dim2=2).mean().item()
    assert self_weight[False] > 0.9
    assert self_weight[True] < 0.5


@pytest.mark.parametrize("cls", [GAL, COGR])
def test_no_detections_gives_zero_graph_without_nan(cls: type) -> None:
    graph = cls(D, C) if cls is COGR else cls(D)
    nodes = torch.zeros(4, C, D, requires_grad=True)
    mask = torch.zeros(4, C, dtype=torch.bool)
    out, adj = graph(nodes, mask, torch.rand(4, C))
    assert torch.equal(out, torch.zeros_like(out))
    assert torch.equal(adj, torch.zeros_like(adj))
    out.sum().backward()
    assert nodes.grad is not None and torch.isfinite(nodes.grad).all()


def test_masked_softmax_rows() -> None:
    logits = torch.randn(3, 5)
    mask = torch.tensor([[1, 1, 0, 0, 1], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]], dtype=torch.bool)
    w = masked_softmax(logits, mask)
    torch.testing.assert_close(w.sum(-1), torch.tensor([1.0, 0.0, 1.0]))
    assert (w[~mask] == 0).all()
    ref = torch.softmax(logits[0, [0, 1, 4]], -1)
    torch.testing.assert_close(w[0, [0, 1, 4]], ref)


# -- Eq. (5) and the graph as a whole -----------------------------------------------------------


@pytest.mark.parametrize("cls", [GAL, COGR])
def test_permuting_detections_permutes_graph_output(cls: type) -> None:
    graph = cls(D, C) if cls is COGR else cls(D)
    nodes, mask = random_nodes(4, C)
    m_p = torch.rand(4, C)
    out, adj = graph(nodes, mask, m_p)
    perm = torch.randperm(C)
    out_p, adj_p = graph(nodes[:, perm], mask[:, perm], m_p)
    assert out.shape == (4, C, 64)
    torch.testing.assert_close(out_p, out[:, perm], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(adj_p, adj[:, perm][:, :, perm], atol=1e-6, rtol=1e-5)


def test_cooccurrence_changes_cogr_not_gal() -> None:
    nodes, mask = random_nodes(4, C, p_valid=1.0)
    m1, m2 = torch.rand(4, C), torch.rand(4, C)
    cogr, gal = COGR(D, C), GAL(D)
    assert not torch.allclose(cogr(nodes, mask, m1)[0], cogr(nodes, mask, m2)[0])
    torch.testing.assert_close(gal(nodes, mask, m1)[0], gal(nodes, mask, m2)[0])

    # Same at the agent level: a different prior M changes the COGR policy only.
    obs = random_obs(8)
    prior1, prior2 = torch.rand(T, C) * 2 - 1, torch.rand(T, C) * 2 - 1
    for variant, changes in [
        ("cogr", True),
        ("cogr_tvd", True),
        ("baseline", False),
        ("gal_tvd", False),
    ]:
        torch.manual_seed(3)
        a1 = make_agent(variant, prior1)
        a2 = make_agent(variant, prior2)
        a2.load_state_dict({**a1.state_dict(), "prior": prior2})
        h = a1.initial_state(8)
        l1, v1, _ = a1(obs, h)
        l2, v2, _ = a2(obs, h)
        assert torch.allclose(l1, l2) != changes, variant
        assert torch.allclose(v1, v2) != changes, variant


def test_gal_layers_residual_and_width() -> None:
    gal = GAL(D, graph_dim=32, num_layers=3)
    assert len(gal.layers) == 3
    assert not isinstance(gal.layers[0].shortcut, torch.nn.Identity)  # D -> 32 projection
    assert isinstance(gal.layers[1].shortcut, torch.nn.Identity)
    nodes, mask = random_nodes(2, C)
    assert gal(nodes, mask)[0].shape == (2, C, 32)


# -- Eq. (6): TVD -------------------------------------------------------------------------------


def test_sinusoidal_embedding_distinguishes_positions() -> None:
    pe = sinusoidal_2d(64, 7, 7).flatten(1).T  # (49, 64)
    assert pe.shape == (49, 64)
    dists = torch.cdist(pe, pe) + torch.eye(49)
    assert dists.min() > 1e-3


def test_tvd_shapes_masking_and_layer_norm() -> None:
    tvd = TransformerVisualDecoder(512, 64, 64, heads=4)
    visual = torch.rand(5, 512, 7, 7)
    graph = torch.randn(5, C, 64)
    mask = torch.rand(5, C) < 0.5
    mask[:, 0] = True
    mask[4] = False  # nothing detected in sample 4
    out = tvd(visual, graph, mask)
    assert out.shape == (5, 49, 64)
    assert torch.isfinite(out).all()
    # Final LN(FC(c) + c): zero mean, unit variance per token (LN's affine is identity at init).
    torch.testing.assert_close(out.mean(-1), torch.zeros(5, 49), atol=1e-5, rtol=0)
    # Masked graph tokens do not influence the output.
    noisy = graph + torch.randn_like(graph) * (~mask)[..., None]
    torch.testing.assert_close(tvd(visual, noisy, mask), out)
    # The graph does influence it where something was detected.
    assert not torch.allclose(tvd(visual, graph * 2, mask)[:4], out[:4])


def test_masked_mha_matches_torch_mha() -> None:
    ours = MaskedMultiheadAttention(64, 64, heads=4)
    ref = torch.nn.MultiheadAttention(64, 4, batch_first=True)
    with torch.no_grad():
        ref.in_proj_weight.copy_(torch.cat([ours.q.weight, ours.k.weight, ours.v.weight]))
        ref.in_proj_bias.copy_(torch.cat([ours.q.bias, ours.k.bias, ours.v.bias]))
        ref.out_proj.weight.copy_(ours.out.weight)
        ref.out_proj.bias.copy_(ours.out.bias)
    q, kv = torch.randn(3, 49, 64), torch.randn(3, 10, 64)
    mask = torch.rand(3, 10) < 0.6
    mask[:, 0] = True
    expected, _ = ref(q, kv, kv, key_padding_mask=~mask)
    torch.testing.assert_close(ours(q, kv, mask), expected, atol=1e-5, rtol=1e-4)


def test_masked_mha_all_masked_and_bf16() -> None:
    """The fused key-bias path: an all-masked sample gives exactly the output bias (and finite
    gradients); under bf16 autocast the output stays close to float32's, with the softmax in
    float32 (masked keys still get exactly zero weight)."""
    ours = MaskedMultiheadAttention(64, 64, heads=4)
    q = torch.randn(4, 49, 64, requires_grad=True)
    kv = torch.randn(4, 10, 64, requires_grad=True)
    mask = torch.rand(4, 10) < 0.6
    mask[:3, 0] = True
    mask[3] = False
    out = ours(q, kv, mask)
    torch.testing.assert_close(out[3], ours.out.bias.expand(49, 64), atol=0, rtol=0)
    out.sum().backward()
    assert q.grad is not None and kv.grad is not None
    assert torch.isfinite(q.grad).all() and torch.isfinite(kv.grad).all()
    assert kv.grad[~mask].abs().max() == 0  # masked keys receive no gradient
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = ours(q, kv, mask)
    assert low.dtype == torch.bfloat16
    torch.testing.assert_close(low.float(), out, atol=0.05, rtol=0.05)
    noisy = kv + torch.randn_like(kv) * (~mask)[..., None]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        torch.testing.assert_close(ours(q, noisy, mask), low, atol=0, rtol=0)


# -- agents -------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("b", [1, 64])
def test_agent_output_shapes(variant: str, b: int) -> None:
    agent = make_agent(variant)
    hidden = agent.initial_state(b)
    assert hidden[0].shape == (b, 512) and hidden[1].shape == (b, 512)
    logits, value, (h, c) = agent(random_obs(b), hidden)
    assert logits.shape == (b, 6)
    assert value.shape == (b,)
    assert h.shape == (b, 512) and c.shape == (b, 512)
    assert torch.isfinite(logits).all() and torch.isfinite(value).all()


@pytest.mark.parametrize(
    ("variant", "overrides"),
    [(v, {}) for v in VARIANTS]
    + [("cogr_tvd", {"learned_qk": False, "target_embed_dim": 8, "gal_layers": 3})],
)
def test_gradients_reach_every_parameter(variant: str, overrides: dict[str, object]) -> None:
    agent = make_agent(variant, **overrides)
    obs = random_obs(6)
    hidden = agent.initial_state(6)
    # Two steps: at the first the LSTM state is zero, so its recurrent weights get no gradient.
    logits1, value1, hidden = agent(obs, hidden)
    logits2, value2, _ = agent(random_obs(6, seed=1), hidden)
    weights = torch.randn(6, 6)
    loss = (weights * (logits1 + logits2)).sum() + (value1 + value2).sum()
    loss.backward()
    for name, p in agent.named_parameters():
        assert p.grad is not None, f"{variant}: no gradient for {name}"
        assert p.grad.abs().sum() > 0, f"{variant}: zero gradient for {name}"
        assert torch.isfinite(p.grad).all(), f"{variant}: non-finite gradient for {name}"


@pytest.mark.parametrize("variant", VARIANTS)
def test_no_detections_is_finite(variant: str) -> None:
    agent = make_agent(variant)
    obs = random_obs(3)
    for k in ("det_features", "det_boxes", "det_scores", "det_mask"):
        obs[k] = torch.zeros_like(obs[k])
    logits, value, hidden = agent(obs, agent.initial_state(3))
    (logits.sum() + value.sum()).backward()
    assert torch.isfinite(logits).all() and torch.isfinite(value).all()
    for name, p in agent.named_parameters():
        assert p.grad is None or torch.isfinite(p.grad).all(), name
    graph, _ = agent.graph_features(obs)
    assert torch.equal(graph, torch.zeros_like(graph))


@pytest.mark.parametrize("variant", ["baseline", "cogr_tvd"])
def test_batch_rows_are_independent(variant: str) -> None:
    agent = make_agent(variant).eval()
    obs = random_obs(5)
    hidden = (torch.randn(5, 512), torch.randn(5, 512))
    logits, value, (h, _) = agent(obs, hidden)
    for i in range(5):
        one = {k: v[i : i + 1] for k, v in obs.items()}
        li, vi, (hi, _) = agent(one, (hidden[0][i : i + 1], hidden[1][i : i + 1]))
        torch.testing.assert_close(li, logits[i : i + 1], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(vi, value[i : i + 1], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(hi, h[i : i + 1], atol=1e-5, rtol=1e-4)


def test_recurrent_state_and_reset() -> None:
    agent = make_agent("cogr_tvd")
    obs = random_obs(4)
    hidden = agent.initial_state(4)
    _, _, hidden = agent(obs, hidden)
    assert hidden[0].abs().sum() > 0
    done = torch.tensor([1.0, 0.0, 1.0, 0.0])
    h, c = reset_hidden(hidden, done)
    assert h[[0, 2]].abs().sum() == 0 and c[[0, 2]].abs().sum() == 0
    torch.testing.assert_close(h[[1, 3]], hidden[0][[1, 3]])
    h_b, _ = reset_hidden(hidden, done.bool())
    torch.testing.assert_close(h_b, h)
    # The memory matters: same observation, different state -> different policy.
    l_fresh, _, _ = agent(obs, agent.initial_state(4))
    l_carried, _, _ = agent(obs, hidden)
    assert not torch.allclose(l_fresh, l_carried)


def test_buffers_are_saved_and_restored() -> None:
    prior = torch.rand(T, C) * 2 - 1
    a = make_agent("cogr_tvd", prior)
    sd = a.state_dict()
    for k in ("prior", "glove", "target_to_category"):
        assert k in sd
    torch.testing.assert_close(sd["prior"], prior)
    assert "graph.layers.0.weight.weight" in sd
    b = make_agent("cogr_tvd", torch.zeros(T, C))
    b.load_state_dict(sd)
    obs = random_obs(2)
    h = a.initial_state(2)
    torch.testing.assert_close(a(obs, h)[0], b(obs, h)[0])


def test_variant_structure_and_parameters_are_separate() -> None:
    kinds = {}
    for v in VARIANTS:
        a = make_agent(v)
        kinds[v] = (type(a.graph).__name__, type(a.fusion).__name__)
    assert kinds == {
        "baseline": ("DetectionSlots", "DetectionConcatFusion"),
        "gal_concat": ("GAL", "ConcatFusion"),
        "cogr": ("COGR", "ConcatFusion"),
        "cogr_tvd": ("COGR", "TVDFusion"),
        "gal_tvd": ("GAL", "TVDFusion"),
    }
    teacher, student = make_agent("gal_tvd"), make_agent("cogr_tvd")
    ids = {id(p) for p in teacher.parameters()}
    assert not any(id(p) in ids for p in student.parameters())


def test_model_config() -> None:
    for v in VARIANTS:
        cfg = ModelConfig.preset(v)
        assert cfg.variant == v
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert ModelConfig.preset("cogr").uses_commonsense and not ModelConfig.preset("cogr").uses_tvd
    assert ModelConfig().hidden_dim == 512 and ModelConfig().graph_dim == 64
    with pytest.raises(ValueError, match="variant"):
        ModelConfig.preset("cogr_pr")
    with pytest.raises(ValueError, match="tvd_heads"):
        ModelConfig(tvd_heads=5)
    with pytest.raises(ValueError, match="unknown field"):
        ModelConfig.from_dict({"variant": "cogr", "hiden_dim": 3})
    assert dataclasses.replace(ModelConfig(), hidden_dim=128).hidden_dim == 128


def test_model_config_from_tyro() -> None:
    import tyro

    cfg = tyro.cli(ModelConfig, args=["--variant", "gal_tvd", "--hidden-dim", "128"])
    assert cfg == ModelConfig(variant="gal_tvd", hidden_dim=128)


def test_build_agent_checks_shapes() -> None:
    cfg = ModelConfig.preset("cogr", glove_dim=G)
    with pytest.raises(ValueError, match="glove"):
        build_agent(cfg, torch.zeros(T, C), torch.zeros(C, 300), torch.arange(T))
    with pytest.raises(ValueError, match="target_to_category"):
        build_agent(cfg, torch.zeros(T, C), torch.zeros(C, G), torch.arange(T - 1))
    with pytest.raises(ValueError, match="target_to_category"):
        build_agent(cfg, torch.zeros(T, C), torch.zeros(C, G), torch.arange(T) + 5)


def test_robothor_family_shapes() -> None:
    # RoboThor-like family: 12 targets over 22 categories (targets are the first 12).
    cfg = ModelConfig.preset("cogr_tvd", glove_dim=G)
    agent = build_agent(cfg, torch.rand(12, 22), torch.randn(22, G), torch.arange(12))
    obs = random_obs(3)
    obs["target"] = torch.tensor([0, 5, 11])
    obs["target_category"] = obs["target"].clone()
    logits, value, _ = agent(obs, agent.initial_state(3))
    assert logits.shape == (3, 6) and value.shape == (3,)


@pytest.mark.parametrize("variant", VARIANTS)
def test_agent_can_fit_a_batch(variant: str) -> None:
    # A dead path (zero init, detached tensor, saturated unit) shows up as a loss that will not
    # go down: fit fixed random labels of a small batch over two recurrent steps.
    agent = make_agent(variant, hidden_dim=64, state_dim=64)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-3)
    obs1, obs2 = random_obs(8, seed=5), random_obs(8, seed=6)
    labels = torch.randint(0, 6, (2, 8))
    losses = []
    for _ in range(40):
        logits1, _, hidden = agent(obs1, agent.initial_state(8))
        logits2, _, _ = agent(obs2, hidden)
        loss = F.cross_entropy(logits1, labels[0]) + F.cross_entropy(logits2, labels[1])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0], f"{variant}: loss {losses[0]:.3f} -> {losses[-1]:.3f}"


def test_state_norm_keeps_the_lstm_input_at_unit_scale_whatever_the_fusion_scale() -> None:
    """The fused state may drift to large values (measured: std 23 in a quick COGR+TVD run);
    the LayerNorm keeps the LSTM's input, and hence its gates, unsaturated. Off, the state
    passes unchanged."""
    obs = random_obs(16)
    for norm in (True, False):
        agent = make_agent("cogr_tvd", state_norm=norm)
        with torch.no_grad():
            agent.fusion.linear.weight.mul_(50.0)  # a fusion whose output has drifted large
            raw = agent.state(obs)
            fed = agent.state_norm(raw)
        assert raw.std() > 10
        if norm:
            torch.testing.assert_close(fed.mean(-1), torch.zeros(16), atol=1e-4, rtol=0)
            torch.testing.assert_close(
                fed.std(-1, unbiased=False), torch.ones(16), atol=1e-2, rtol=0
            )
        else:
            assert torch.equal(fed, raw)


def test_stored_configs_without_state_norm_load_as_built_without_it() -> None:
    stored = ModelConfig.preset("gal_tvd").to_dict()
    assert stored["state_norm"] is True
    del stored["state_norm"]  # a checkpoint written before the field existed
    assert ModelConfig.from_dict(stored).state_norm is False


def test_baseline_is_the_lineage_detection_fc_without_graph_attention() -> None:
    """Table I row 1 (DOA / VTNet lineage): per-slot FC 263 -> 49, image channels, no attention."""
    from cogrnav.models.fusion import LINEAGE_SLOT_DIM, DetectionConcatFusion, DetectionSlots
    from cogrnav.models.graph import GraphAttentionLayer, GraphReasoner
    from cogrnav.models.tvd import TransformerVisualDecoder

    agent = make_agent("baseline", state_dim=96)
    kinds = {type(m) for m in agent.modules()}
    assert not kinds & {GraphReasoner, GAL, COGR, GraphAttentionLayer, TransformerVisualDecoder}
    assert not any(isinstance(m, torch.nn.MultiheadAttention) for m in agent.modules())
    assert isinstance(agent.graph, DetectionSlots) and agent.graph.in_dim == LINEAGE_SLOT_DIM
    assert tuple(agent.graph.fc.weight.shape) == (49, LINEAGE_SLOT_DIM)
    assert isinstance(agent.fusion, DetectionConcatFusion)
    assert tuple(agent.fusion.pointwise.weight.shape) == (64, 64 + C, 1, 1)
    assert tuple(agent.fusion.linear.weight.shape) == (96, 7 * 7 * 64)

    obs = random_obs(3)
    slots, adjacency = agent.graph_features(obs)
    assert slots.shape == (3, C, 49) and adjacency.shape == (3, C, C)
    assert torch.equal(adjacency, torch.zeros_like(adjacency))  # no edges, no message passing
    empty = obs["det_mask"] == 0
    assert empty.any() and slots[empty].abs().sum() == 0
    assert agent.state(obs).shape == (3, 96)
    logits, value, (h, c) = agent(obs, agent.initial_state(3))
    assert logits.shape == (3, 6) and value.shape == (3,) and h.shape == (3, 512)

    # A slot depends only on its own detection: changing another slot leaves it unchanged.
    other = dict(obs)
    other["det_features"] = obs["det_features"].clone()
    valid = obs["det_mask"][0].nonzero().flatten()
    i, j = int(valid[0]), int(valid[1])
    other["det_features"][0, j] += 1.0
    s2, _ = agent.graph_features(other)
    torch.testing.assert_close(s2[0, i], slots[0, i])
    assert not torch.allclose(s2[0, j], slots[0, j])
    # GloVe is not an input of the lineage baseline.
    a2 = make_agent("baseline", state_dim=96)
    a2.load_state_dict({**agent.state_dict(), "glove": torch.randn(C, G)})
    torch.testing.assert_close(a2.graph_features(obs)[0], slots)


def test_old_baseline_configs_load_as_gal_concat() -> None:
    old = {k: v for k, v in ModelConfig.preset("baseline").to_dict().items() if k != "schema"}
    assert ModelConfig.from_dict(old).variant == "gal_concat"  # stored before issue 11
    assert ModelConfig.from_dict(ModelConfig.preset("baseline").to_dict()).variant == "baseline"
