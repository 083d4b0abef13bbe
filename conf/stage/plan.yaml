# +stage=plan
name: plan
