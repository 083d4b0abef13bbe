# +stage=evaluate (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: evaluate
stages:          # what each chosen file adds; selecting several merges them
  evaluate: true
