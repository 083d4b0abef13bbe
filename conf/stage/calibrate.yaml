# +stage=calibrate
name: calibrate
