"""MQTT out to a broker and Home Assistant: `publisher` (a bus subscriber), `topics`, `discovery`,
`settings` ([mqtt])."""
