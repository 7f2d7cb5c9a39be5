"""The Neely & Kim (1986) cat cochlea: the element (:mod:`.element`) and the published
parameter tables (:mod:`.published`)."""
