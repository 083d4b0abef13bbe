# +stage=synth (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: synth
stages:          # what each chosen file adds; selecting several merges them
  synth: true
