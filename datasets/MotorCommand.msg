# sgmorph_msgs/msg/MotorCommand: one command per joint, matched by name (a lab's custom type).
builtin_interfaces/Time stamp
string[] name
float64[] command
