"""Stage 4: the choreographer, an LSTM actor-critic that orders the behaviours."""
