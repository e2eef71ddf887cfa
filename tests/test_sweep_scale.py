"""The scale model of a sweep on a Dask cluster (flexarm.experiments.sweep.scale) against its closed forms."""

import math

import pytest

from flexarm.experiments.sweep.scale import TaskCosts, client_bound, scheduler_bound, simulate_sweep, worker_bound


@pytest.mark.parametrize("workers, per_worker, chunk", [(1, 3, 10), (4, 5, 7), (256, 2, 100)])
def test_free_pipeline_runs_at_the_workers_rate(workers, per_worker, chunk):
    # no overhead anywhere: each worker runs per_worker chunks back to back, makespan = per_worker chunk case_s
    costs = TaskCosts(case_s=0.03)
    p = simulate_sweep(costs, workers * per_worker * chunk, chunk, workers)
    assert p.makespan_s == pytest.approx(per_worker * chunk * 0.03, rel=1e-12)
    assert p.efficiency == pytest.approx(1.0, rel=1e-12) and p.cases_per_s == pytest.approx(workers / 0.03)


def test_last_chunk_holds_the_rest():
    p = simulate_sweep(TaskCosts(case_s=0.5), 5, 2, 1)  # chunks 2, 2, 1 on one worker
    assert p.makespan_s == pytest.approx(2.5, rel=1e-12)
    p = simulate_sweep(TaskCosts(case_s=0.5), 5, 2, 3)  # 2, 2, 1 on three workers: the longest chunk
    assert p.makespan_s == pytest.approx(1.0, rel=1e-12)


def test_window_of_two_hides_the_round_trip():
    costs = TaskCosts(case_s=1.0, latency_s=0.1)
    # the next chunk is queued on the worker: only the first trip out and the last one back show
    assert simulate_sweep(costs, 10, 1, 1).makespan_s == pytest.approx(10.0 + 0.1, rel=1e-12)
    # one chunk in flight: every chunk pays the round trip
    assert simulate_sweep(costs, 10, 1, 1, window=1).makespan_s == pytest.approx(10 * 1.1, rel=1e-12)


def test_client_bound_regime():
    # cheap cases, a costly store write per chunk: the client takes chunk / client_s cases per second
    costs = TaskCosts(case_s=1e-6, store_s=0.01, result_s=0.002, submit_s=0.001, store_per_case_s=1e-5)
    chunk, workers = 20, 64
    p = simulate_sweep(costs, 2000 * chunk, chunk, workers)
    assert costs.client_s(chunk) == pytest.approx(0.013 + 20 * 1e-5)
    assert p.cases_per_s == pytest.approx(client_bound(costs, chunk), rel=2e-3)
    assert p.limited_by == "client" and p.efficiency < 0.01
    # bigger chunks move the bound: the fixed cost is shared by more cases
    assert simulate_sweep(costs, 2000 * chunk, 10 * chunk, workers).cases_per_s > 5 * p.cases_per_s


def test_worker_bound_regime_and_scheduler():
    costs = TaskCosts(case_s=0.02, worker_task_s=0.05, scheduler_s=1e-3, store_s=1e-3)
    chunk, workers = 50, 8
    p = simulate_sweep(costs, 200 * chunk * workers, chunk, workers)
    assert worker_bound(costs, chunk, workers) == pytest.approx(workers * 50 / (0.05 + 50 * 0.02))
    assert p.cases_per_s == pytest.approx(worker_bound(costs, chunk, workers), rel=2e-3)
    assert p.limited_by == "workers"
    # a scheduler slower than the workers' chunk rate caps the throughput at chunk / scheduler_s
    slow = TaskCosts(case_s=1e-4, scheduler_s=0.01)
    q = simulate_sweep(slow, 100_000, 10, 64)
    assert q.cases_per_s == pytest.approx(scheduler_bound(slow, 10), rel=2e-3) and scheduler_bound(slow, 10) == 1000.0
    assert q.limited_by == "scheduler"


def test_more_workers_never_slower_in_the_model():
    costs = TaskCosts(case_s=0.03, latency_s=0.002, scheduler_s=2e-4, worker_task_s=0.003, submit_s=5e-4,
                      result_s=5e-4, store_s=0.008, store_per_case_s=2e-5)
    rates = [simulate_sweep(costs, 100_000, 100, w).cases_per_s for w in (1, 2, 4, 16, 64, 256)]
    assert all(b >= a * (1 - 1e-9) for a, b in zip(rates, rates[1:]))
    assert rates[-1] <= client_bound(costs, 100) * (1 + 1e-9)


def test_inputs_are_checked():
    with pytest.raises(ValueError, match=r"TaskCosts\.case_s = 0 .*> 0"):
        TaskCosts(case_s=0)
    with pytest.raises(ValueError, match=r"TaskCosts\.latency_s = -1.0 .*>= 0"):
        TaskCosts(case_s=1.0, latency_s=-1.0)
    with pytest.raises(ValueError, match=r"TaskCosts\.store_s = inf"):
        TaskCosts(case_s=1.0, store_s=math.inf)
    with pytest.raises(ValueError, match=r"TaskCosts\.case_s must be a real number"):
        TaskCosts(case_s="1")
    costs = TaskCosts(case_s=1.0)
    for name, kw in (("cases", dict(cases=0)), ("chunk", dict(chunk=0)), ("workers", dict(workers=1.5)),
                     ("window", dict(window=0))):
        args = {"cases": 10, "chunk": 2, "workers": 1, **kw}
        with pytest.raises(ValueError, match=rf"^{name} "):
            simulate_sweep(costs, **args)
    with pytest.raises(TypeError, match="costs must be a TaskCosts"):
        simulate_sweep({"case_s": 1.0}, 10, 2, 1)
