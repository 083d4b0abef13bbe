# +stage=normalize (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: normalize
stages:          # what each chosen file adds; selecting several merges them
  normalize: true
