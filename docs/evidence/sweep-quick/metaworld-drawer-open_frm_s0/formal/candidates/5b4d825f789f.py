import numpy as np


def reward_function(observation, action, target_pos):
    gripper_open_weight = 0.4480
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0854
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = gripper_open + action_effort
    return total, {"gripper_open": gripper_open, "action_effort": action_effort}
