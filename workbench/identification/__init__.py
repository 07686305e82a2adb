"""Batch identification of the dynamic parameters pi (the design card's offline identification).

* :mod:`.base`: the base parameters, the identifiable linear combinations of pi, found
  numerically from the regressor (QR with column pivoting);
* :mod:`.data`: identification data (measured or simulated) and its derivatives;
* :mod:`.estimate`: ordinary, weighted and physically consistent least squares, with
  standard deviations and a full pi_hat a controller can use.
"""
