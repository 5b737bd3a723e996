"""Software-in-the-loop: the SIL target as a child process, the daemon against it,
fault-injecting links and the fault campaign."""
