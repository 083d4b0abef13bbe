# +stage=all (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: all
stages:          # what each chosen file adds; selecting several merges them
  all: true
