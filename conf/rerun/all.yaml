# Log every trial (large recordings on the full dataset).
enabled: true
trials: all
