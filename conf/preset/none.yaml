# @package _global_
# No preset: the groups' own defaults (every experiment selects this).
