"""What acts on the grid: the wide-area controller interface (static gains,
policies, the SCS, output limits), dynamic (LTI) controllers, the WADC
channel and the local PSS."""
