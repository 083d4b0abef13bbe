# +stage=synth
name: synth
