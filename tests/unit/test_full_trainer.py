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


def test_noisy_copies_and_their_consistency_term():
    from stereo2view.training.data import Batch
    from stereo2view.training.full_trainer import consistency_loss, noisy_copies

    img = torch.full((2, 3, 8, 16), 0.5)
    gt = torch.arange(2 * 8 * 16, dtype=torch.float32).view(2, 8, 16)
    occ = torch.zeros(2, 8, 16, dtype=torch.bool)
    b = noisy_copies(Batch(img, img.clone(), gt, gt, occ, occ, (-4, 4)), 0.05)
    assert b.left.shape == (4, 3, 8, 16) and b.disp_left.shape == (4, 8, 16) and b.drange == (-4, 4)
    assert torch.equal(b.disp_left[:2], b.disp_left[2:])  # the same scenes, the same ground truth
    assert not torch.equal(b.left[:2], b.left[2:])  # under different noise
    assert 0.03 < float((b.left - 0.5).std()) < 0.07 and b.left.min() >= 0 and b.left.max() <= 1
    same = torch.ones(4, 8, 16)
    assert float(consistency_loss(same)) == 0.0
    apart = torch.cat([torch.zeros(2, 8, 16), torch.full((2, 8, 16), 3.0)])
    assert abs(float(consistency_loss(apart)) - 2.5) < 1e-6  # smooth-L1 of 3 px


def test_a_resumed_run_may_add_the_consistency_term(tmp_path):
    import dataclasses

    torch.manual_seed(0)
    train_full(dataclasses.replace(_cfg(tmp_path, 1), batch_size=2))
    ck = train_full(dataclasses.replace(_cfg(tmp_path, 2), batch_size=2, consistency=0.5))
    assert torch.load(ck, weights_only=False)["step"] == 2
    lines = (tmp_path / "log.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[-1] == "consistency" and len(lines) == 3  # the header grew once, rows kept
    first, second = (dict(zip(header, line.split(","), strict=True)) for line in lines[1:])
    assert first["consistency"] == "" and float(second["consistency"]) >= 0
