"""Policies and learners: the policy API (``policy``), the classical searchers
(``baselines``) and the DQN learner (``dqn``), one home each."""
