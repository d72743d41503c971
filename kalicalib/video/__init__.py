"""Video: frames in (:mod:`.io`), shot cuts (:mod:`.cuts`), court-plane tracking
(:mod:`.tracking`), one camera per shot (:mod:`.shot`), and the streaming
:class:`VideoRegistrar` (:mod:`.registrar`)."""
