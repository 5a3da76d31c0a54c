import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.0717
    first_obj_pos_to_target_pos_weight = 0.0162
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_target_pos_temperature = 0.3445
    hand_pos_to_target_pos_weight = 0.4836
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    action_effort_weight = 0.0389
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos + hand_pos_to_target_pos + action_effort
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_target_pos": hand_pos_to_target_pos, "action_effort": action_effort}
