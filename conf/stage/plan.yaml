# +stage=plan (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: plan
stages:          # what each chosen file adds; selecting several merges them
  plan: true
