# +stage=fpca
name: fpca
