"""The bottom layer: pieces every other layer may use (errors, argument types).

soclab's layers import only downward: ``common`` ← ``levels`` ← ``model``, ``data`` ←
``experiment``, ``analysis`` ← the command line. What sits here has no soclab import.
"""
