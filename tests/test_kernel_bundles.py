"""Each kernel bundle's fields are its kernel's leading parameters, name for name.

A bundle is unpacked into its kernel by position (``kernel(*bundle, ...)``), so a kernel
parameter renamed or moved without its bundle would feed the kernel the wrong array. A
kernel fed by several bundles in a row lists them in the order they are unpacked; adding a
bundle is one row of ``BUNDLES``.
"""

from __future__ import annotations

import inspect

import pytest

from formulations import _condensing as condensing_kernels
from formulations import _condensing_varying as varying_kernels
from formulations import _kernels as formulation_kernels
from qpbench.control import _kernels as control_kernels
from qpbench.measure import _kernels as measure_kernels
from qpbench.world import _kernels as world_kernels
from qpbench.world import _linearise as linearise_kernels

BUNDLES = [
    (formulation_kernels.write_horizon, (formulation_kernels.HorizonMaps,)),
    (formulation_kernels.write_stages, (formulation_kernels.StageMaps,)),
    (formulation_kernels.write_mpc, (formulation_kernels.MPCWriteArrays,)),
    (formulation_kernels.write_lmpc, (formulation_kernels.LMPCWriteArrays,)),
    (formulation_kernels.shift, (formulation_kernels.ShiftArrays,)),
    (condensing_kernels.condense_vectors, (condensing_kernels.CondenseArrays,)),
    (condensing_kernels.expand_condensed, (condensing_kernels.ExpandArrays,)),
    (varying_kernels.predict, (varying_kernels.PredictionArrays,)),
    (varying_kernels.condense_stages, (varying_kernels.PredictionArrays,
                                       varying_kernels.StageVectorArrays,
                                       varying_kernels.StageCostArrays)),
    (world_kernels.window_nearest, (world_kernels.SearchTables,)),
    (world_kernels.nearest_waypoint, (world_kernels.SearchTables,)),
    (world_kernels.project_at, (world_kernels.ProjectionTables,)),
    (world_kernels.project_many, (world_kernels.ProjectionTables,)),
    (world_kernels.project_near, (world_kernels.SearchTables, world_kernels.ProjectionTables)),
    (world_kernels.lap_step, (world_kernels.LapStepArrays,)),
    (measure_kernels.residuals, (measure_kernels.ResidualArrays,)),
    (control_kernels.nearest_around, (control_kernels.SafeSetSearch,)),
    (linearise_kernels.linearise_steps, (linearise_kernels.StepMaps,)),
]


@pytest.mark.parametrize(
    ("kernel", "bundles"), BUNDLES,
    ids=[f"{kernel.py_func.__name__}-{'+'.join(b.__name__ for b in bundles)}"
         for kernel, bundles in BUNDLES],
)
def test_a_bundle_names_its_kernels_leading_parameters(kernel, bundles):
    fields = [name for bundle in bundles for name in bundle._fields]
    parameters = list(inspect.signature(kernel.py_func).parameters)
    assert fields == parameters[: len(fields)]
    assert len(fields) < len(parameters), "a bundle leaves the step's own arguments explicit"


def test_every_bundle_of_the_kernel_modules_is_checked():
    modules = (formulation_kernels, condensing_kernels, varying_kernels, world_kernels,
               measure_kernels, control_kernels, linearise_kernels)
    defined = {obj for module in modules for obj in vars(module).values()
               if isinstance(obj, type) and issubclass(obj, tuple)
               and obj.__module__ == module.__name__}
    assert defined == {bundle for _, bundles in BUNDLES for bundle in bundles}
