"""Chapter 5: cooperative learning of predator avoidance, the pure pieces.

``params`` (the ``[learning]`` table), ``qlearning`` (state, reward, (5.3), (5.4) and its sane
variants, action selection, divergence), ``maf`` (majority action following, Algorithm 4),
``safe_places`` (Figure 5.4's escape points) and ``topology`` (the measure T of 5.5.3). No
transport, no clock, no world imports; rows + directed edges like agent/control.
"""
