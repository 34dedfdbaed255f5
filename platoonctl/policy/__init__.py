"""Join/leave policies.  ``platoonctl.policy.base`` holds the protocol and the built-ins."""
