# +stage=all
name: all
