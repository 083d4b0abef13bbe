# +stage=fpca (one of several: +stage=[calibrate,identify] runs both, in pipeline order)
name: fpca
stages:          # what each chosen file adds; selecting several merges them
  fpca: true
