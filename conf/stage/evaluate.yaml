# +stage=evaluate
name: evaluate
