"""What every stage is built from, apart from any one technique or the registry.

    ports    Port, FAMILIES, mip_shapes (the MIP chain's layout)
    params   StageParams, param(role=, tune=), the parameter roles, tuning_space
    view     View (the shared pinhole camera)
    image    Image (a value between stages, on the host, the device, or both)
    context  RunContext (what a stage sees while it runs)
    checks   check_stage_inputs (one check of a stage's inputs, before it runs)
    stage    Stage (the base class: ports, Params, run)
    schedule Schedule (how a stage's kernels are launched on a device)
    runner   run_stage_class (one stage on numpy arrays, no graph)

Nothing here imports a stage, the registry, the graph or the evidence layers.
"""
