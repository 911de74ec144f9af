# expect: 1: the mission is empty
