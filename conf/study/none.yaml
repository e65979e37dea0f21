# @package _global_
# No study: the default run (the profile's class groups on the default data).
