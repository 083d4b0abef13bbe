# +stage=identify (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: identify
stages:          # what each chosen file adds; selecting several merges them
  identify: true
