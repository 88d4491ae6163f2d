"""eh_assets.defs.executors without a cluster of processes: a step asking for Dask worker
resources that no worker has fails at once, naming the step and the fix (an in-process Dask
cluster of threads stands in for the scheduler and its workers)."""

from __future__ import annotations

import dagster as dg
import pytest

from eh_assets.defs.executors import GPU_RESOURCES, _check_resources

distributed = pytest.importorskip("distributed", reason="dask distributed is not installed")
from dagster_dask.executor import get_dask_resource_requirements  # noqa: E402


class _Step:
    def __init__(self, key: str, tags: dict[str, str]) -> None:
        self.key, self.tags = key, tags


class _Plan:  # the one method of ExecutionPlan the check reads
    def __init__(self, steps: list[_Step]) -> None:
        self.steps = steps

    def get_steps_to_execute_by_level(self):
        return [self.steps]


PLAN = _Plan([_Step("boxes_2d", {}), _Step("egoformer_model", dict(GPU_RESOURCES))])


@pytest.mark.parametrize("resources, fails", [(None, True), ({"GPU": 1}, False)])
def test_a_gpu_step_needs_a_gpu_worker(resources, fails):
    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=None, resources=resources) as cluster, \
            distributed.Client(cluster) as client:
        if not fails:
            _check_resources(client, PLAN, get_dask_resource_requirements)
            return
        with pytest.raises(dg.DagsterInvariantViolationError, match="step egoformer_model asks for Dask worker "
                                                                   "resources GPU=1.*--resources GPU=1"):
            _check_resources(client, PLAN, get_dask_resource_requirements)
