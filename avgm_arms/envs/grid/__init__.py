"""The paper's MAgent2 grid-world tasks: ``grid_lift``, ``grid_triplelift``, ``grid_pursuit``,
``grid_tiger`` (each module defines ``Config`` and ``Env``; the engine wrapper is :mod:`.core`)."""
