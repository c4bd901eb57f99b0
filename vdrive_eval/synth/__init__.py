"""Deterministic nuScenes-format synthetic scenes for tests and the embedded default data.

- :mod:`vdrive_eval.synth.world`: the world as Python objects (``generate_world``, ``World``,
  ``SceneWorld``, ``EgoTrack``, ``AgentTrack``);
- :mod:`vdrive_eval.synth.roads`: the road network (``RoadNetwork``, ``Road``, ``Lane``, ``Junction``);
- :mod:`vdrive_eval.synth.vehicle`: the ego's kinematic bicycle model and driver;
- :mod:`vdrive_eval.synth.tables`: the nuScenes table writer; :mod:`vdrive_eval.synth.sidecar`: the
  ``vdrive_world.json`` sidecar (road geometry, ego controls) and its loader ``load_world``;
- :mod:`vdrive_eval.synth.dataset`: ``write_dataset(out, n_scenes, seed, version, val_fraction)``;
- :mod:`vdrive_eval.synth.default`: the embedded default dataset and its ground truth.
"""
