"""Drivers: problems set up once and solved many times (creeping; the time stepper next)."""
