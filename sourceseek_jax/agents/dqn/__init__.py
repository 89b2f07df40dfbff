"""The DQN learner: ``networks`` (the Q-network and its greedy policy),
``losses`` (TD targets and the loss) and ``train`` (schedules, the update, the
scanned loop, the ``Trainer``)."""
