# Root config of the pipeline. Every key is typed and documented in
# pipeline/config/ (the structured schema `base_config`): an unknown key or a
# value of the wrong type fails at start-up. Choose a stage with +stage=<name>.
defaults:
  - base_config          # the typed schema (pipeline/config/__init__.py)
  - dataset: synthetic   # synthetic (default) | ue_adl (recorded Vicon data)
  - arm: adl             # joint ranges D_q: adl (daily living, default) | wide (sport, wheelchair use)
  - rerun: sample        # sample | all | off: which trials go to the .rrd logs
  - override hydra/launcher: joblib   # -m sweeps run their jobs in parallel
  - override hydra/help: pipeline     # `python -m pipeline --help` lists the stages
  - _self_

hydra:
  job:
    name: pipeline          # fixed job name (python -m gives none of its own)
    chdir: false            # stages resolve paths against the launch directory
    config:
      override_dirname:     # sweep job folders are named by the overrides, less these
        exclude_keys: [paths.root, paths.raw, paths.processed, paths.shared, compute.n_jobs, compute.progress,
                       compute.scheduler_address, compute.connect_timeout_s, compute.worker_timeout_s]
  run:                      # <time>-<process id>: runs started in the same second get their own folders
    dir: outputs/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${pipeline.run_id:}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}-${pipeline.run_id:}
    subdir: ${hydra.job.override_dirname}   # one folder per job, named by its overrides
  launcher:
    n_jobs: 2               # parallel sweep jobs (this project's machines have 2 cores)
  callbacks:
    failed_jobs:            # a failed sweep job is marked FAILED, the others go on; the sweep exits 2
      _target_: pipeline.sweep.FailedJobs
