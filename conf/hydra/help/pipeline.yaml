# Help text of `python -m pipeline --help`.
app_name: pipeline
header: |
  ${hydra.help.app_name}: human-like arm motion from functional principal components.

  Usage: python -m pipeline +stage=<stage> [key=value ...]
         python -m pipeline -m +stage=<stage> key=a,b ...   (sweep; jobs in outputs/multirun/)
footer: |
  Stages (+stage=...), run in this order by +stage=all:
    synth      generate the synthetic Phase-Space marker dataset (data/raw/<dataset>/<key>/, alias latest)
    calibrate  per-subject calibration of the 14 arm-model parameters (eq. 1-2)
    identify   EKF joint-angle identification of every trial (eq. 3)
    normalize  time normalisation onto a common grid (eq. 4)
    fpca       per-joint functional PCA with scikit-fda (eq. 5-8)
    plan       planning experiments: free motion, obstacles, Tables 3-4 (eq. 10-19)

  Every key is typed (pipeline/config/); see README.md for the main ones.
template: |
  ${hydra.help.header}
  == Configuration groups ==
  $APP_CONFIG_GROUPS
  == Config ==
  $CONFIG
  ${hydra.help.footer}
