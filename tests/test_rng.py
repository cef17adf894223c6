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


def test_wilson_interval_hand_worked():
    from tsc.stats import seed_std, wilson

    lo, hi = wilson(5, 20)  # p = 0.25, n = 20: the textbook Wilson interval [0.112, 0.469]
    assert abs(lo - 0.1119) < 1e-3 and abs(hi - 0.4687) < 1e-3
    assert wilson(0, 50)[0] == 0.0 and 0.0 < wilson(0, 50)[1] < 0.08
    assert abs(seed_std([98.5, 98.5, 0.0, 0.0, 0.0]) - 53.95) < 0.01  # the paper's 39.59 ± 53.77 is a sample std
