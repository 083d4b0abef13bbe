# +stage=identify
name: identify
