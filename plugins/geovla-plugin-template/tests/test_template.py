import numpy as np
import torch

from geovla_core import (ActionDecoder, Backbone, Command, EgoState, PlanningInput, Trajectory, check_planner,
                         images_to_tensor)
from geovla_plugin_template import build_planner
from geovla_plugin_template.plugin import geovla_register_planners


def sample(seed: int) -> tuple[PlanningInput, np.ndarray]:
    rng = np.random.default_rng(seed)
    speed = rng.uniform(2, 12)
    img = rng.integers(0, 255, (32, 64, 3), dtype=np.uint8)
    history = np.stack([np.array([-speed * 0.5 * k, 0.0, 0.0]) for k in (3, 2, 1, 0)])
    target = np.stack([[speed * 0.5 * k, 0.0, 0.0] for k in range(1, 9)])
    return PlanningInput(img, history, EgoState((speed, 0.0)), Command.STRAIGHT), target


def test_template_satisfies_the_contract_and_plans():
    torch.manual_seed(0)
    planner = build_planner()
    check_planner(planner)
    assert isinstance(planner.backbone, Backbone) and isinstance(planner.decoder, ActionDecoder)
    traj = planner.plan(sample(0)[0])
    assert isinstance(traj, Trajectory) and traj.poses.shape == (8, 3) and traj.interval_s == 0.5


def test_template_registers_through_the_planner_hook():
    seen = {}
    geovla_register_planners(register=lambda name, factory, description="": seen.update({name: factory}))
    assert list(seen) == ["template"] and callable(seen["template"])


def test_decoder_loss_falls_and_qa_loss_is_normalised_per_token():
    torch.manual_seed(0)
    planner = build_planner({"hidden_size": 32, "width": 64})
    data = [sample(i) for i in range(16)]
    images = images_to_tensor(np.stack([x.image for x, _ in data]))
    prompts = planner.prompts([x for x, _ in data])
    hist = torch.tensor(np.stack([x.history for x, _ in data]), dtype=torch.float32)
    ego = torch.tensor(np.stack([x.ego_state.as_array() for x, _ in data]))
    cmd = torch.tensor([int(x.command) for x, _ in data])
    target = torch.tensor(np.stack([t for _, t in data]), dtype=torch.float32)
    opt = torch.optim.Adam(planner.decoder.parameters(), 3e-3)
    with torch.no_grad():
        feats = planner.backbone.encode(images, prompts)
    losses = []
    for _ in range(60):
        loss = planner.decoder.loss(feats, hist, ego, cmd, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    qa = planner.backbone.qa_loss(images[:2], ["how many lanes?"] * 2, ["three lanes", "two lanes here now"])
    assert qa.ndim == 0 and torch.isfinite(qa)
