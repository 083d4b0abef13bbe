# +stage=calibrate (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: calibrate
stages:          # what each chosen file adds; selecting several merges them
  calibrate: true
