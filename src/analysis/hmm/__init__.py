"""Hidden Markov models of §3: Stage-I parallel HMMs, Stage-II multi-stream discrete parallel HMM,
and the IOHMM baseline of §5."""
