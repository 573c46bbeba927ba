"""The control core: the fixed-rate loop and what it steps each cycle (controllers, friction
observers, the safety supervisor, references), the clocks it runs on, and the hardware
abstraction (HAL) it drives. Nothing here knows which backend runs."""
