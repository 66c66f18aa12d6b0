"""Prosody-driven head-gesture animation (Sargin et al., ICASSP 2007).

Data flows one way through the subpackages::

    corpus → features → hmm → synthesis → evaluation
                     plots / render  (used by notebooks)

Lower layers never import higher ones.
"""

__version__ = "0.1.0"
