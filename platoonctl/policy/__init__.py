"""Join/leave policies.  ``platoonctl.policy.base`` holds the protocol, the built-ins and the
resolver (``resolve_policy``); ``platoonctl.policy.drl`` the trained (DRL) policy files;
``platoonctl.policy.identity`` a trained policy's content hash."""
