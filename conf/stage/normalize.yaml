# +stage=normalize
name: normalize
