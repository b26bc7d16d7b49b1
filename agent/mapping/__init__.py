"""Chapter 6: distributed scalar-field mapping with consensus filters, and active sensing.

Pure code shared by both engines (no transport, no clock):

* ``params``: the ``[sensing]`` keys of the mapping (filter, fusion, l_c, r_s, c_v, bounds...)
  and the map grid (``Grid``), one declaration each (scenario and agent config);
* ``weights``: Weight Design 1 (6.15) with bound (6.18), Weight Design 2 (6.21) with bound
  (6.23), Metropolis (6.26), as dense matrices (central reference) and per link;
* ``filters``: consensus filter rounds over the observers of a cell (per-link, ``np.bincount``
  sums: the same floats in both engines) and the dense central reference of each filter,
  including the corrected ``ratio`` filter that reaches (6.7) exactly;
* ``fusion``: the temporal fusion (6.37)-(6.39) as ``weighted`` (inclusive sum),
  ``weighted_literal`` (as printed: the sum stops at t - 1) and ``normal_average``;
* ``path``: the boustrophedon path of the virtual leader (Section 6.4);
* ``active``: the distance controller (Algorithm 7) and the potential controller's attractive
  (Algorithm 8, 6.46) and repulsive (Algorithm 9, 6.48) forces;
* ``law``: the laws ``mapping_multi_com``, ``mapping_mia``, ``active_distance``,
  ``active_attract``, ``active_attract_repulse`` and the ``cf`` round channel.
"""
