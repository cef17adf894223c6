import torch

from tsc.rng import CounterRNG, derive_keys


def test_streams_do_not_depend_on_the_batch():
    a = CounterRNG(derive_keys(1, torch.arange(10)))
    b = CounterRNG(derive_keys(1, torch.arange(3, 5)))
    for _ in range(150):  # crosses several cache refills of different block sizes
        assert torch.equal(a.uniform()[3:5], b.uniform())


def test_uniform_and_choices_are_uniform():
    rng = CounterRNG(derive_keys(7, torch.arange(50_000)))
    u = torch.stack([rng.uniform() for _ in range(8)])
    assert 0 < u.min() and u.max() <= 1 and abs(u.mean().item() - 0.5) < 0.01
    counts = torch.bincount(rng.choice(torch.tensor([[True, False, True]] * 50_000)), minlength=3)
    assert counts[1] == 0 and abs(counts[0].item() - 25_000) < 700
    enabled = torch.tensor([[2, 0, 1]] * 50_000)
    picks = rng.choice_from(enabled, torch.full((50_000,), 2.0))
    assert set(picks.unique().tolist()) == {0, 2}


def test_choice_from_never_picks_past_the_count():
    rng = CounterRNG(torch.zeros(3, dtype=torch.long))
    rng.uniform = lambda: torch.ones(3)  # the largest draw, u = 1
    assert rng.choice_from(torch.tensor([[4, 5, 6]] * 3), torch.tensor([1.0, 2.0, 3.0])).tolist() == [4, 5, 6]
