import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_temperature = 0.3113
    first_obj_pos_to_target_pos_weight = 0.3513
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    action_effort_weight = 0.0778
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos + action_effort
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "action_effort": action_effort}
