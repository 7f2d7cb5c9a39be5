"""The Neely & Kim (1986) cat cochlea: the element (:mod:`.element`); its published
parameter sets are read by :mod:`timesim.config.neely_kim`."""
