"""The full model's trainer: a run resumes where it stopped (step, wall time, data stream) and the
refinement joins an already trained net without disturbing its state."""

import torch

from stereo2view.training.full_trainer import FullTrainConfig, train_full


def _cfg(out, steps, refine=0):
    return FullTrainConfig(
        out=out,
        steps=steps,
        batch_size=1,
        height=64,
        width=128,
        threads=1,
        workers=0,
        checkpoint_every=1,
        val_every=10_000,
        val_scenes=4,
        textures="all",  # whatever is found: the procedural textures without ../shared
        ranges="movie",
        bf16=False,
        max_layers=2,
        refine=refine,
    )


def test_resume_then_add_the_refinement(tmp_path):
    torch.manual_seed(0)
    ck_path = train_full(_cfg(tmp_path, 2))
    first = torch.load(ck_path, weights_only=False)
    assert first["step"] == 2 and first["data_stream"]["next_batch"] == 2
    assert "refine" not in first["config"]["completion"]
    assert len(first["optim"]["param_groups"]) == 2

    train_full(_cfg(tmp_path, 3, refine=8))  # resumes at step 2 and adds the refinement
    second = torch.load(ck_path, weights_only=False)
    assert second["step"] == 3 and second["wall"] >= first["wall"]
    assert second["config"]["completion"]["refine"] == 8
    assert [g["name"] for g in second["optim"]["param_groups"]] == ["stage1", "completion", "refine"]
    moved = [k for k in first["model"] if not torch.equal(first["model"][k], second["model"][k])]
    assert any(k.startswith("stage1.") for k in moved)  # training went on from the saved weights
    assert any(k.startswith("completion.ref_") for k in second["model"])
    assert set(second["ema"]) == set(second["model"])  # the weight average got the refinement too
    k = "stage1.log_scale"
    assert not torch.equal(second["ema"][k], second["model"][k])  # an average, not a copy

    train_full(_cfg(tmp_path, 4))  # the saved config brings the refinement back without the flag
    third = torch.load(ck_path, weights_only=False)
    assert third["step"] == 4 and third["config"]["completion"]["refine"] == 8
    log_steps = [int(line.split(",")[0]) for line in (tmp_path / "log.csv").read_text().splitlines()[1:]]
    assert log_steps == [1, 2, 3, 4]


def test_weight_average_update():
    from stereo2view.training.full_trainer import update_ema

    net, avg = torch.nn.BatchNorm1d(3), torch.nn.BatchNorm1d(3)
    with torch.no_grad():
        net.weight.fill_(1.0)
        avg.weight.fill_(0.0)
        net.running_mean.fill_(5.0)
    update_ema(avg, net, 0.9)
    assert torch.allclose(avg.weight, torch.full((3,), 0.1)) and torch.equal(
        avg.running_mean, net.running_mean
    )
