// Stand-ins for the Unity and ML-Agents types that the npcskills Unity kit uses, so that
// tests/test_engine_kits.py can compile the generated Agent with Mono's mcs and run it.
// Signatures as ML-Agents 3.0 declares them (Unity-Technologies/ml-agents,
// com.unity.ml-agents/Runtime/Agent.cs: CollectObservations(VectorSensor),
// OnActionReceived(ActionBuffers); Runtime/Sensors/VectorSensor.cs:
// AddObservation(float); Runtime/Actuators/IActionReceiver.cs: ActionBuffers with
// ContinuousActions / DiscreteActions; Runtime/Actuators/ActionSegment.cs: Offset, Length,
// Array, the indexer). Only the members the kit touches; the bodies are the test's own.
using System;
using System.Collections.Generic;

namespace UnityEngine
{
    public class MonoBehaviour { }
}

namespace Unity.MLAgents.Sensors
{
    public class VectorSensor
    {
        public VectorSensor(int observationSize, string name = null)
        {
            Recorded = new List<float>(observationSize);
        }

        public void AddObservation(float observation)
        {
            Recorded.Add(observation);
        }

        // Not ML-Agents API: what the test reads back, in the order it was added.
        public readonly List<float> Recorded;
    }
}

namespace Unity.MLAgents.Actuators
{
    public struct ActionSegment<T> where T : struct
    {
        public readonly int Offset;
        public readonly int Length;

        public ActionSegment(T[] actionArray)
            : this(actionArray ?? new T[0], 0, actionArray == null ? 0 : actionArray.Length) { }

        public ActionSegment(T[] actionArray, int offset, int length)
        {
            Array = actionArray ?? new T[0];
            Offset = offset;
            Length = length;
        }

        public T[] Array { get; }

        public T this[int index]
        {
            get
            {
                if (index < 0 || index >= Length)
                {
                    throw new IndexOutOfRangeException("action index " + index);
                }
                return Array[Offset + index];
            }
            set
            {
                if (index < 0 || index >= Length)
                {
                    throw new IndexOutOfRangeException("action index " + index);
                }
                Array[Offset + index] = value;
            }
        }
    }

    public struct ActionBuffers
    {
        public ActionSegment<float> ContinuousActions { get; }
        public ActionSegment<int> DiscreteActions { get; }

        public ActionBuffers(float[] continuousActions, int[] discreteActions)
            : this(new ActionSegment<float>(continuousActions), new ActionSegment<int>(discreteActions)) { }

        public ActionBuffers(ActionSegment<float> continuousActions, ActionSegment<int> discreteActions)
        {
            ContinuousActions = continuousActions;
            DiscreteActions = discreteActions;
        }
    }
}

namespace Unity.MLAgents
{
    public class Agent : UnityEngine.MonoBehaviour
    {
        public virtual void CollectObservations(Sensors.VectorSensor sensor) { }

        public virtual void OnActionReceived(Actuators.ActionBuffers actions) { }
    }
}
