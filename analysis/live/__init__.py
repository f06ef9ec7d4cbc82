"""Maps while a session is recorded: LGMs on tiles that grow with the robot
(``analysis.live.tiles``) fed message by message from a recording being written
(``analysis.live.mapper``), and the live Rerun view on top (``analysis.view.live``)."""
